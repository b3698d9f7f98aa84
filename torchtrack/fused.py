"""Optional ``torch.compile`` of the cost's elementwise hot spots.

The cost of a large pool is dominated by chains of elementwise tensor operations over millions
of elements (the z-buffer's pixel tests, the inside-outside test of buried nodes, the line
searches' edge strength). Eagerly, every operation in a chain writes its result to memory;
compiled, a chain becomes one loop. Functions decorated with ``@fused`` are plain torch (they
run eagerly by default, and everything is correct without compilation); with compilation on they
go through ``torch.compile(dynamic=True)`` the first time they are called, and fall back to eager
for good, with one warning, if compilation fails (no C++ compiler, an unsupported backend).

Compilation is off by default: a cold compile of all kernels takes a minute, a warm one (the
inductor cache under ``/tmp``) a few seconds, which a short run does not win back. Turn it on:

* ``TORCHTRACK_COMPILE=1`` in the environment, or
* ``torchtrack.fused.enable(True)`` in a program, or
* ``--compile`` on ``torchtrack track`` / ``compare`` and on ``scripts/bench.py``.

No function here may contain a data-dependent shape (``nonzero``, boolean indexing): those stay
in the callers, so that each kernel compiles to one graph.
"""
from __future__ import annotations

import functools
import os
import warnings

import torch

_ENABLED = os.environ.get("TORCHTRACK_COMPILE", "0").strip().lower() not in ("", "0", "false", "no", "off")


def enabled() -> bool:
    """Whether ``@fused`` functions are compiled."""
    return _ENABLED


def enable(on: bool = True) -> None:
    """Turn compilation of the ``@fused`` kernels on or off (process-wide)."""
    global _ENABLED
    _ENABLED = bool(on)


def fused(fn):
    """Decorator: run ``fn`` compiled when ``enabled()``, else eagerly (see the module docstring)."""
    state = {"compiled": None, "failed": False}

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if not _ENABLED or state["failed"] or torch.is_grad_enabled() and any(
                isinstance(a, torch.Tensor) and a.requires_grad for a in args):
            return fn(*args, **kwargs)
        if state["compiled"] is None:
            state["compiled"] = torch.compile(fn, dynamic=True)
        try:
            return state["compiled"](*args, **kwargs)
        except Exception as e:  # noqa: BLE001 - any compiler failure: fall back to eager, once
            state["failed"] = True
            warnings.warn(f"torchtrack: compiling {fn.__name__} failed ({type(e).__name__}: {e}); "
                          "running it eagerly", RuntimeWarning, stacklevel=2)
            return fn(*args, **kwargs)

    return wrapper
