"""Ctrl-C and SIGTERM reach the command through IPOPT (CasADi would turn them into a failed
solve), a build stops without storing the cut solve, and a damaged chunk is set aside."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from lap_standin import StandinSolve
from test_dataset import META, _tasks

from lapmodel.interrupts import interrupt_signal, stop_on_signals, user_interrupted
from lapmodel.surrogate.store import build_dataset, read_rows

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_solve_is_not_a_failed_solve_but_an_interrupt(signum):
    from lapmodel.ocp import LapOCP
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    ocp = LapOCP(load_track("zandvoort", 20.0), load_vehicle("inmotion"))
    timer = threading.Timer(0.05, os.kill, (os.getpid(), signum))
    with stop_on_signals():
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            ocp.solve(0.06)
            time.sleep(5)  # a solve faster than the timer: the handler interrupts the sleep
        assert user_interrupted() and interrupt_signal() == signum
    timer.join()
    assert not user_interrupted()  # the record lives only as long as the block


def test_a_signal_during_a_best_response_to_a_mixture_is_an_interrupt():
    """The double oracle's best-response NLP (as every other solve) lets SIGTERM through."""
    import numpy as np

    from lapmodel.nash.lap_game import load_game_params
    from lapmodel.nash.mixture import MixtureResponder
    from lapmodel.nash.plans import PairingModel, plan_from_solution
    from lapmodel.ocp import LapOCP
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    track, vehicle = load_track("zandvoort", 20.0), load_vehicle("inmotion")
    ocp = LapOCP(track, vehicle)
    lap_a, lap_b = ocp.solve(0.053), ocp.solve(0.048)
    pm = PairingModel(track, vehicle, load_game_params(), True, -0.2, (0.053, 0.048), (700.0, 700.0))
    a = plan_from_solution(lap_a, 0, track, vehicle, "A", t0=0.0)
    b = plan_from_solution(lap_b, 1, track, vehicle, "B", t0=-0.2)
    responder = MixtureResponder(pm, 1, 1)
    responder._solver("cold")  # built before the signal: the signal lands inside IPOPT
    x0 = responder.start_from(b, [a])
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM))
    with stop_on_signals():
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            responder.solve([a], np.ones(1), x0, "cold")
            time.sleep(5)  # a solve faster than the timer: the handler interrupts the sleep
        assert interrupt_signal() == signal.SIGTERM
    timer.join()


def test_a_signal_inside_a_c_callback_is_raised_again_outside_it_and_not_printed(capsys):
    """numba compiling a kernel calls back into Python from C: an interrupt raised there is
    swallowed by the C caller; the user's Ctrl-C must still stop the command, quietly."""
    import ctypes

    callback = ctypes.CFUNCTYPE(None)(lambda: os.kill(os.getpid(), signal.SIGINT))
    with stop_on_signals():
        with pytest.raises(KeyboardInterrupt):
            callback()
            time.sleep(5)  # the interrupt comes back here, a moment after the callback
        assert interrupt_signal() == signal.SIGINT
    assert "Exception ignored" not in capsys.readouterr().err


def test_a_keyboard_interrupt_raised_by_code_is_not_the_users():
    with stop_on_signals():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            assert not user_interrupted()


def test_a_damaged_chunk_is_set_aside_and_the_build_goes_on(tmp_path, capsys):
    out = tmp_path / "d.parquet"
    tasks = _tasks()
    solve = StandinSolve()

    def dying_map(fn, chunk):
        for t in chunk:
            if t == tasks[10]:
                raise KeyboardInterrupt
            yield fn(t)

    with pytest.raises(KeyboardInterrupt):
        build_dataset(out, tasks, solve, dying_map, meta=META, chunk_size=4)
    parts = sorted((tmp_path / "d.parquet.parts").glob("chunk_*.parquet"))
    assert len(parts) == 2
    parts[0].write_bytes(b"PAR1 not really parquet")
    report = build_dataset(out, tasks, solve, map, meta=META, chunk_size=4)
    err = capsys.readouterr().err
    assert str(parts[0]) in err and "set aside" in err
    assert (tmp_path / "d.parquet.parts" / (parts[0].name + ".corrupt")).is_file()
    assert report.already_done == 4 and report.solved_now == len(tasks) - 4
    table, _ = read_rows(out)
    keys = sorted(zip(table["sample_id"].to_pylist(), table["repeat"].to_pylist(), strict=True))
    assert keys == sorted((t.sample_id, t.repeat) for t in tasks)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_build_dataset_stops_within_seconds_of_a_signal(tmp_path, signum):
    out = tmp_path / "d.parquet"
    cmd = [sys.executable, "-m", "racesim.cli", "lapmodel", "build-dataset", "--samples", "3",
           "--test-samples", "0", "--repeats", "0", "--chunk-size", "1", "--ds", "20", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(20.0)  # into the game's build or its first solve (minutes of work)
    proc.send_signal(signum)
    t0 = time.monotonic()
    solved, err = proc.communicate(timeout=120)
    stopped_after = time.monotonic() - t0
    assert proc.returncode == 128 + signum, err
    assert "interrupted" in err and "Traceback" not in err
    assert stopped_after < 20, stopped_after  # a solve alone takes longer
    assert not out.exists() and not list(tmp_path.glob("**/*.tmp"))
    chunks = sorted((tmp_path / "d.parquet.parts").glob("chunk_*.parquet"))
    rows = sum(pq.read_metadata(c).num_rows for c in chunks)
    assert rows == sum(line.startswith("[") for line in solved.splitlines())  # the cut solve is not stored
    again = subprocess.run(cmd + ["--max-solves", "0"], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert read_rows(out)[0].num_rows == rows


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_an_interrupt_ends_the_pools_workers_instead_of_waiting_for_them():
    from racesim.parallel import _running, make_executor

    with pytest.raises(KeyboardInterrupt), make_executor(2) as ex:
        ex.map(_sleep, [600.0, 600.0])
        pids = list(ex._pool._processes)
        raise KeyboardInterrupt
    assert len(pids) == 2 and not any(_running(pid) for pid in pids)


def _run_script(script: str) -> subprocess.CompletedProcess:
    """``python -c script`` from the repository, its output captured."""
    return subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_idle_copies_of_this_process_end_quietly_when_an_interrupt_aborts_the_pool():
    """Forked workers inherit the command's SIGTERM handler; terminated while they wait for a
    job they must not print a KeyboardInterrupt traceback."""
    script = ("from lapmodel.interrupts import stop_on_signals\n"
              "from racesim.parallel import ProcessPoolExecutor\n"
              "with stop_on_signals():\n"
              "    ex = ProcessPoolExecutor(2, inherit=True)\n"
              "    ex.start()\n"
              "    ex.abort()\n"
              "print('aborted')\n")
    done = _run_script(script)
    assert done.returncode == 0 and done.stdout.strip() == "aborted", done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr


def test_a_copy_made_under_the_handlers_ends_quietly_on_sigterm_and_leaves_ctrl_c_to_its_maker():
    """A forked worker holds the command's handlers until its own set-up runs; a signal in
    that window must not record itself nor print a KeyboardInterrupt traceback."""
    script = ("import os, signal, time\n"
              "from lapmodel.interrupts import stop_on_signals, user_interrupted\n"
              "with stop_on_signals():\n"
              "    pid = os.fork()\n"
              "    if pid == 0:\n"
              "        os.kill(os.getpid(), signal.SIGINT)\n"
              "        time.sleep(0.05)\n"
              "        print('copy goes on', user_interrupted(), flush=True)\n"
              "        os.kill(os.getpid(), signal.SIGTERM)\n"
              "        time.sleep(5)\n"
              "        os._exit(0)\n"
              "    _, status = os.waitpid(pid, 0)\n"
              "print('copy ended by', os.WTERMSIG(status) if os.WIFSIGNALED(status) else None)\n")
    done = _run_script(script)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["copy goes on False", f"copy ended by {int(signal.SIGTERM)}"], done.stdout
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr


def test_a_signal_inside_exec_of_source_text_is_raised_once_out_of_it(tmp_path):
    """A KeyboardInterrupt out of exec() of source text marks the interrupt as unhandled in
    CPython, and ``python -m`` then ends with SIGINT (returncode -2) whatever its status; the
    interrupt waits until the source text is done, and the status is the command's."""
    (tmp_path / "exec_then_wait.py").write_text(
        "import os, signal, sys, threading, time\n"
        "from lapmodel.interrupts import stop_on_signals\n"
        "def main():\n"
        "    with stop_on_signals():\n"
        "        try:\n"
        "            threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()\n"
        "            exec('import time\\nt0 = time.monotonic()\\nwhile time.monotonic() - t0 < 1.0:\\n    pass\\n')\n"
        "            print('out of exec', flush=True)\n"
        "            time.sleep(10)\n"
        "            return 0\n"
        "        except KeyboardInterrupt:\n"
        "            return 130\n"
        "sys.exit(main())\n")
    done = subprocess.run([sys.executable, "-m", "exec_then_wait"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 130, (done.returncode, done.stderr)
    assert done.stdout.strip() == "out of exec" and "Traceback" not in done.stderr


def test_a_worker_that_has_exited_is_not_running():
    from racesim.parallel import _running

    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    assert _running(child.pid)
    assert not _running(os.getppid())  # alive, but not a child of this process
    child.kill()
    deadline = time.monotonic() + 30
    while _running(child.pid) and time.monotonic() < deadline:  # killed, not yet reaped: a zombie
        time.sleep(0.05)
    assert not _running(child.pid)
    child.wait()
    assert not _running(child.pid)  # reaped


def test_ctrl_c_during_a_tournament_on_two_workers_stops_it_cleanly(tmp_path):
    # the out directory appears once the command has started its work; interrupted in the
    # races then, it says so, exits 130 and leaves no worker and no output behind
    out = tmp_path / "t"
    proc = subprocess.Popen([sys.executable, "-m", "racesim.cli", "tournament", "scenarios/tournament.toml",
                             "--races", "67", "--workers", "2", "--out", str(out), "--json"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"}, start_new_session=True)
    deadline = time.monotonic() + 60
    while not out.is_dir() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)  # into the pool's start or the races
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT" in err and "Traceback" not in err
    assert not list(out.iterdir())
    left = [p for p in Path("/proc").glob("[0-9]*") if _session_of(int(p.name)) == proc.pid]
    assert not left


def _session_of(pid: int) -> int | None:
    try:
        return os.getsid(pid)
    except (ProcessLookupError, PermissionError):
        return None


@pytest.mark.parametrize("after_s", [0.3, 4.0])
def test_ctrl_c_during_a_training_on_two_workers_stops_it_cleanly(tmp_path, after_s):
    # while the workers start up, and while they race: exit 130, no traceback from either
    # process, no worker left, and no policy (only whole checkpoints) written
    (tmp_path / "race.toml").write_text('[race]\ntrack = "zandvoort"\nlaps = 6\n\n[[cars]]\nname = "A"\n'
                                        'strategy = "zeta"\n\n[[cars]]\nname = "B"\nstrategy = "zeta"\n'
                                        'start_gap_s = 0.5\n')
    (tmp_path / "train.toml").write_text('[train]\nscenario = "race.toml"\ntotal_timesteps = 1000000\n\n'
                                         '[ppo]\nn_steps = 64\nn_envs = 4\nbatch_size = 64\nn_epochs = 1\n\n'
                                         '[pool]\nstrategies = ["zeta"]\neval_interval = 5000\neval_seeds = 1\n')
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "racesim.cli", "train", str(tmp_path / "train.toml"),
                             "--out", str(out), "--workers", "2", "--json"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"}, start_new_session=True)
    deadline = time.monotonic() + 60
    while not out.is_dir() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(after_s)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted by SIGINT" in err and "Traceback" not in err
    assert not (out / "policy.safetensors").exists()
    # multiprocessing's resource tracker ends when it sees this process gone: give it a moment
    deadline = time.monotonic() + 10
    while (left := [p for p in Path("/proc").glob("[0-9]*") if _session_of(int(p.name)) == proc.pid]) \
            and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, [(p / "cmdline").read_bytes() for p in left]
