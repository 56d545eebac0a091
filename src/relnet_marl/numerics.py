"""Portable arithmetic: the same bits from the same config on every x86-64 CPU with AVX2.

Two libraries under torch pick their kernels by the CPU they run on: MKL (every matrix
product here) by vendor and instruction set, ATen (elementwise work and reductions) by
instruction set. The results differ in the last bit, and Switch amplifies the last bit
into another policy, so "the same config gives the same numbers" holds across machines
only with both pinned (``run.numerics = "portable"``):

- ``MKL_CBWR=COMPATIBLE``: MKL's conditional-numerical-reproducibility branch that runs on
  every x86 vendor's CPU. MKL's named branches (``AVX2``, ``AVX512``) exist only on Intel
  CPUs: elsewhere MKL silently runs its ``AUTO`` branch instead (Intel's documentation
  says so, and ``MKL_VERBOSE=1`` on an AMD EPYC prints ``CNR:AUTO,STRICT`` for
  ``MKL_CBWR=AVX2,STRICT``), so an AVX2 pin would give AMD and Intel different bits.
- ``ATEN_CPU_CAPABILITY=avx2``: ATen's AVX2 kernels, the same machine code on every CPU
  that has AVX2, with or without AVX-512.

Both are read once per process, at its first MKL call and its first vectorised kernel
(not at ``import torch``), so they must be in the environment before torch computes
anything. ``request`` puts them in ``os.environ``, which this process (if it has not
computed yet), its worker processes and a local Ray instance inherit; Ray tasks also get
them through their ``runtime_env`` (``environment``); ``ensure`` confirms that this process
really runs them. ``native`` sets nothing: the machine's own (fastest) kernels, the same
numbers on this machine only.

The guarantee needs the same torch and MKL builds on both machines: the committed results
were made with torch 2.13.0 (``REFERENCE_TORCH``).
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
import sys
from typing import Any

MODES = ("portable", "native")
"""The values of ``run.numerics`` (``relnet_marl.config.validate`` checks them)."""

PORTABLE_ENV = {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "avx2"}
"""The environment that pins both libraries' kernels (see the module docstring)."""

REFERENCE_TORCH = "2.13.0"
"""The torch release the committed results and the shipped reference digests were made with."""

_MKL_BRANCHES = {0: "OFF", 1: "OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 8: "SSE4_2"}
_MKL_BRANCHES.update({10: "AVX2", 12: "AVX512", 14: "AVX512_E1", 15: "AVX512_E2"})
_MKL_STRICT = 0x10000


class NumericsError(ValueError):
    """``run.numerics=portable`` asked of a process whose torch already computed with
    other kernels; the message is meant for the user."""


def environment(mode: str) -> dict[str, str]:
    """The environment variables a process needs before its first torch operation to
    compute in ``mode`` (none for ``native``)."""
    return dict(PORTABLE_ENV) if mode == "portable" else {}


def request(mode: str) -> None:
    """Put ``mode``'s variables into this process's environment: in force for this process
    if torch has not computed yet, and for every process it starts from now on."""
    os.environ.update(environment(mode))


@functools.cache  # one lookup per process: Trainer and summary ask for every run
def _mkl_library() -> ctypes.CDLL | None:
    """torch's CPU library, where the wheels link MKL statically (None without MKL)."""
    import torch

    if not torch.backends.mkl.is_available():
        return None
    lib_dir = os.path.join(os.path.dirname(torch.__file__), "lib")
    for name in ("libtorch_cpu.so", "libtorch_cpu.dylib", "torch_cpu.dll"):
        try:
            lib = ctypes.CDLL(os.path.join(lib_dir, name))
        except OSError:
            continue
        if hasattr(lib, "mkl_serv_cbwr_get"):
            return lib
    return None


def active() -> dict[str, Any]:
    """What this process computes with: ATen's kernels, MKL's reproducibility branch
    (``None`` where it cannot be read), torch's release and the machine's architecture.
    Reading fixes both libraries' choice for the rest of the process, as their first use
    would."""
    import torch

    mkl = None
    lib = _mkl_library()
    if lib is not None:
        get = lib.mkl_serv_cbwr_get
        get.restype, get.argtypes = ctypes.c_int, [ctypes.c_int]
        value = get(-1)  # MKL_CBWR_ALL: the branch and the STRICT flag
        mkl = _MKL_BRANCHES.get(value & 0xFFFF, str(value & 0xFFFF))
        mkl += ",STRICT" if value & _MKL_STRICT else ""
    return {
        "aten": torch.backends.cpu.get_cpu_capability(),
        "mkl": mkl,
        "torch": torch.__version__.split("+")[0],
        "machine": platform.machine(),
    }


def record(mode: str) -> dict[str, Any]:
    """What a run computed with, as its ``summary.json`` says it: the mode asked for, and
    ATen's kernels, MKL's branch and torch's release as this process runs them."""
    state = active()
    return {"mode": mode, "aten": state["aten"], "mkl": state["mkl"], "torch": state["torch"]}


@functools.cache  # the CPU does not change while a process runs
def _has_avx2() -> bool | None:
    """Whether the CPU has AVX2 (None where the kernel does not say)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return "avx2" in line.split()
    except OSError:
        return None
    return None


def unavailable(state: dict[str, Any]) -> str | None:
    """Why portable numerics cannot hold on this machine (None: they hold), from what
    ``active`` reports after ``request("portable")``."""
    if state["machine"].lower() not in ("x86_64", "amd64"):
        return f"this is not an x86-64 CPU ({state['machine']})"
    if state["mkl"] is None:
        return "this torch build has no MKL"
    if _has_avx2() is False:
        return "this CPU has no AVX2"
    return None


@functools.cache  # once per process
def _note(text: str) -> None:
    print(f"relnet: note: {text}", file=sys.stderr)


def ensure(mode: str) -> dict[str, Any] | None:
    """Make this process compute in ``mode`` and confirm it; returns ``active()`` for
    ``portable`` (None for ``native``, which sets and checks nothing).

    Where portable numerics cannot hold (not x86-64, no AVX2, torch without MKL) one note
    on stderr says so and what still holds; a process whose torch already computed with
    other kernels is refused with a ``NumericsError`` naming the variables to set."""
    if mode != "portable":
        return None
    request(mode)
    state = active()
    why = unavailable(state)
    if why is not None:
        _note(
            f"run.numerics=portable cannot hold: {why}; a run's numbers are the same on"
            " this machine for the same config and seeds, not across machines"
        )
        return state
    wanted = {"aten": "AVX2", "mkl": PORTABLE_ENV["MKL_CBWR"]}
    got = {key: state[key] for key in wanted}
    if got != wanted:
        variables = " ".join(f"{k}={v}" for k, v in PORTABLE_ENV.items())
        raise NumericsError(
            f"run.numerics=portable: torch in this process already computes with ATen"
            f" {got['aten']} and MKL branch {got['mkl']}; set {variables} before its first"
            " operation (relnet's command line does) or use run.numerics=native"
        )
    if state["torch"] != REFERENCE_TORCH:
        _note(
            f"torch {state['torch']}: portable numerics give the same numbers on every"
            f" x86-64 machine with this torch, not those committed with torch {REFERENCE_TORCH}"
        )
    return state
