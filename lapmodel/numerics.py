"""The CPU code paths of a training, pinned so that its bytes do not depend on the machine.

torch picks its kernels by the widest vector unit of the CPU: MKL's matrix products and
ATen's vectorised element-wise kernels (tanh, the optimizer's updates) take an AVX-512 path
where there is one and an AVX2 path elsewhere, and the two round differently. A policy is
the end of two million such steps, each rounding feeding the next race, and a surrogate of
thousands of epochs, so one command with one seed trains different weights on the two kinds
of machine (docs/rl.md, "Reproducible training"). Pinned to AVX2, which x86-64 machines of
the last decade have, the bytes are those of any such machine with the same wheels.

Both libraries read these variables when they first compute, not when they load: setting
them before the first torch operation of the process is enough. A value already in the
environment wins (``MKL_CBWR=AUTO`` runs unpinned).
"""

from __future__ import annotations

import os

PINNED: dict[str, str] = {"MKL_CBWR": "AVX2", "ATEN_CPU_CAPABILITY": "avx2"}
"""MKL's conditional numerical reproducibility branch, and ATen's kernel capability."""


def pin_cpu_kernels() -> None:
    """Pin torch's CPU code paths (:data:`PINNED`) unless the environment names its own."""
    for name, value in PINNED.items():
        os.environ.setdefault(name, value)
