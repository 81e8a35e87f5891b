"""docs/api.md runs as written: every ```python block, in order, in one namespace.

Blocks marked ```python no-run (minutes-long solves, a viewer) are skipped. The blocks run
in a temporary working directory holding a copy of ``scenarios/``, so the files they
write land there and the scenario paths resolve as they do from the repository root.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "api.md"
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """(line number, code) of every block whose info string is exactly ``python``."""
    blocks = []
    for m in FENCE.finditer(text):
        if m.group(1).strip() == "python":
            blocks.append((text.count("\n", 0, m.start()) + 2, m.group(2)))
    return blocks


def test_fence_parsing_skips_no_run_and_other_languages() -> None:
    text = "```python\na = 1\n```\n```python no-run\nb = 2\n```\n```toml\nc = 3\n```\n"
    assert python_blocks(text) == [(2, "a = 1\n")]


def test_api_doc_snippets_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import strategies.registry as base

    blocks = python_blocks(DOC.read_text(encoding="utf-8"))
    assert len(blocks) >= 10, "docs/api.md lost its examples"
    shutil.copytree(ROOT / "scenarios", tmp_path / "scenarios")
    monkeypatch.chdir(tmp_path)
    registry = dict(base._REGISTRY)  # the doc registers strategies: leave no trace for other tests
    namespace: dict[str, object] = {"__name__": "docs_api"}
    try:
        for line, code in blocks:
            try:
                exec(compile(code, f"{DOC}:{line}", "exec"), namespace)  # noqa: S102
            except Exception as exc:
                raise AssertionError(f"docs/api.md block at line {line} failed: {exc!r}") from exc
    finally:
        base._REGISTRY.clear()
        base._REGISTRY.update(registry)
        import matplotlib.pyplot as plt

        plt.close("all")
    for f in ("out/z45/laps.parquet", "out/z45/race.png", "out/z45/race.rrd",
              "out/z45/race-solved.rrd", "out/cup/heatmap.png", "lap.png"):
        assert (tmp_path / f).is_file(), f
