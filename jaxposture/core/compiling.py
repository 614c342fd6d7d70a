"""How the package compiles the programs it jits itself (the CLI, batch, compare, tune, bench).

On CPU these programs are hundreds of small elementwise kernels, on which XLA:CPU's MLIR fusion
emitters spend a fixed compile time each; its elemental emitters compile them in about two thirds
of the time and run them as fast (``python experiments/compile_options.py``; docs/performance.md),
so the package's own jits use them. Functions you ``jax.jit`` yourself keep XLA's defaults; pass
``compiler_options=jaxposture.compiler_options()`` to get the same.

XLA hands each kernel to LLVM, whose loop vectoriser gives up on a loop that needs more than 128
runtime checks that its arrays do not overlap: a kernel reading hundreds of arrays (the unrolled
3-D distance kernel with obstacles per arm, the planar step's long fusions) then runs one element
at a time. :func:`vectorize_wide_kernels` raises that limit, through ``XLA_FLAGS`` (an LLVM option
is global to the process, so no ``compiler_options`` can carry it); the command line calls it.

Where asked (``JAXPOSTURE_COMPILATION_CACHE``), the command line keeps what it compiles on disk
(:func:`use_compilation_cache`, JAX's own persistent cache), so that running the same program again
loads it instead of compiling it.

Set ``JAXPOSTURE_XLA_EMITTERS=default`` to keep XLA's defaults in the package too (both). Where the
installed XLA does not know the emitter option (an older or a future release), it is not passed.
The LLVM option is not probed (a fresh interpreter costs ~2 s per command; the suite probes it):
an LLVM that did not know it would stop the process at its first compile, naming it.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
from typing import Any, Callable

import jax

_BY_BACKEND = {"cpu": {"xla_cpu_use_fusion_emitters": False}}  # per backend: GPU and TPU keep XLA's defaults
_OPTIONS = _BY_BACKEND["cpu"]
XLA_FLAG = " ".join(f"--{k}={str(v).lower()}" for k, v in _OPTIONS.items())  # the same, for XLA_FLAGS
ENV = "JAXPOSTURE_XLA_EMITTERS"
# The checks stay (an overlap would run the scalar loop), so the values are the same either way.
LLVM_FLAG = "--xla_backend_extra_options=-vectorize-memory-check-threshold=10000"


def use_default_emitters() -> bool:
    """Whether ``JAXPOSTURE_XLA_EMITTERS=default`` asks for XLA's default emitters."""
    choice = os.environ.get(ENV, "elemental")
    if choice not in ("elemental", "default"):
        raise ValueError(f"{ENV} must be 'elemental' or 'default', got {choice!r}")
    return choice == "default"


def vectorize_wide_kernels() -> bool:
    """Let LLVM vectorise kernels that read hundreds of arrays: append :data:`LLVM_FLAG` to
    ``XLA_FLAGS``, read when JAX's backend starts, so call it before any JAX operation. Returns
    whether it did: not under ``JAXPOSTURE_XLA_EMITTERS=default``, nor where ``XLA_FLAGS``
    already sets ``xla_backend_extra_options`` (yours are kept). Subprocesses inherit it.

    Measured in docs/performance.md#wide-kernels-vectorised (the planar rollout about 1.3x, the
    3-D rollout with obstacles per arm about 2x)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if use_default_emitters() or "xla_backend_extra_options" in flags:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {LLVM_FLAG}".strip()
    return True


CACHE_ENV = "JAXPOSTURE_COMPILATION_CACHE"


def use_compilation_cache() -> str | None:
    """Where ``JAXPOSTURE_COMPILATION_CACHE`` names a folder, keep compiled programs in it (JAX's
    persistent cache), so that a later process running the same program (same code, shapes,
    options and JAX) loads it instead of compiling it. Call it before the first compile. Returns
    the folder in use, or None.

    Off unless asked for, as in JAX: XLA:CPU refuses every entry it wrote on some Intel hosts and
    logs an error for each (jax-ml/jax#38445). The entries go in a subfolder per host CPU, since
    the loader refuses an entry compiled for another one (a home folder shared by a cluster).
    A folder JAX already has (``JAX_COMPILATION_CACHE_DIR``) is kept. Its size is not limited
    (JAX's limit needs ``filelock``, not a dependency): delete the folder to empty it.

    Raises:
      ValueError: the folder cannot be made or written, in one line naming it.
    """
    if jax.config.jax_compilation_cache_dir or not jax.config.jax_enable_compilation_cache:
        return jax.config.jax_compilation_cache_dir if jax.config.jax_enable_compilation_cache else None
    choice = os.environ.get(CACHE_ENV, "")
    if not choice:
        return None
    folder = os.path.join(os.path.expanduser(choice), f"host-{_host_cpu()}")
    try:
        os.makedirs(folder, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError(13, "Permission denied")
    except OSError as error:
        raise ValueError(f"{CACHE_ENV}: cannot use {choice!r} as a folder ({error.strerror})") from None
    jax.config.update("jax_compilation_cache_dir", folder)
    return folder


def _host_cpu() -> str:
    """12 hex digits naming this host's CPU: its model and feature flags where Linux lists them."""
    try:
        with open("/proc/cpuinfo") as info:
            lines = [line for line in info if line.startswith(("vendor_id", "model name", "flags"))][:3]
    except OSError:
        lines = [platform.machine(), platform.processor()]
    return hashlib.sha256("".join(lines).encode()).hexdigest()[:12]


def compiler_options() -> dict[str, Any] | None:
    """The ``compiler_options`` the package's own jits pass to XLA (a fresh dict), or None for
    XLA's defaults: on CPU the elemental emitters; on other backends (GPU, TPU) none.

    Checked once per process, by compiling a one-operation program with them (this initialises
    JAX's backend, so it is called at the first compile, never at import).
    """
    backend = jax.default_backend()
    return dict(_BY_BACKEND[backend]) if _known(backend) else None


@functools.cache
def _known(backend: str) -> bool:
    """Whether the package's options apply on ``backend``: it has some, the environment does not
    refuse them, and this XLA knows them."""
    if use_default_emitters() or backend not in _BY_BACKEND:
        return False
    try:
        jax.jit(lambda x: x + 1, compiler_options=_BY_BACKEND[backend]).lower(1.0).compile()
    except Exception:  # noqa: BLE001 - an XLA without the option (its error type varies by version)
        return False
    return True


class _Jit:
    """``jax.jit(fun, **kwargs)`` with :func:`compiler_options`, made at its first use so that
    importing the package does not start JAX's backend (``jax.distributed`` must come first)."""

    def __init__(self, fun: Callable, **kwargs: Any):
        functools.update_wrapper(self, fun)
        self._fun, self._kwargs, self._jitted = fun, kwargs, None

    def _get(self):
        if self._jitted is None:
            options = compiler_options()
            kwargs = self._kwargs if options is None else {**self._kwargs, "compiler_options": options}
            self._jitted = jax.jit(self._fun, **kwargs)
        return self._jitted

    def __call__(self, *args: Any, **kwargs: Any):
        return self._get()(*args, **kwargs)

    def lower(self, *args: Any, **kwargs: Any):
        return self._get().lower(*args, **kwargs)

    def trace(self, *args: Any, **kwargs: Any):
        return self._get().trace(*args, **kwargs)


def jit(fun: Callable, **kwargs: Any) -> Callable:
    """``jax.jit(fun, **kwargs)``, compiled with :func:`compiler_options` (call it, or ``.trace``, ``.lower``)."""
    return _Jit(fun, **kwargs)
