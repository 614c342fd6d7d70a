"""Many episodes as one compiled program: vmap over a batch axis, chunked, sharded over devices.

A batch is described the way ``jax.vmap`` describes one: ``scene_axes`` and ``params_axes`` are
prefixes of the scene and parameter pytrees holding 0 (this leaf has a leading batch axis) or
None (shared by the whole batch). So a d_s × Δω grid batches only the parameters, a set of random
starts only ``theta0``, and a scene suite whole scenes of equal padded shape.

Chunks of the batch run one after another through the same compiled program (the last chunk is
padded), so a grid larger than memory streams through it. When several devices are visible the
batch axis of each chunk is laid out over a 1-D :class:`jax.sharding.Mesh` with a
:class:`~jax.sharding.NamedSharding` and XLA partitions the program; across hosts, call
:func:`initialize_distributed` first (``jax.distributed``).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import methods
from .core import compiling
from .core.params import ControllerParams
from .core.pytree import replace, stack, traced_fields  # noqa: F401 - stack: batch.stack, as before
from .rollout import Summary, Trajectory, rollout
from .scene import Scene

BATCH_AXIS = "batch"


def _is_none(x: Any) -> bool:
    return x is None


def _full_axes(axes: Any, tree: Any) -> Any:
    """``axes`` broadcast from a prefix to every leaf of ``tree``."""
    return jax.tree.broadcast(axes, tree, is_leaf=_is_none)


def batch_size(tree: Any, axes: Any) -> int | None:
    """The common leading size of the leaves marked 0 in ``axes``; None when nothing is batched."""
    sizes = set()
    # tree.map, not a zip of leaves: an absent optional field (None) is a leaf of the axes only
    jax.tree.map(
        lambda ax, x: None if ax is None or x is None else sizes.add(np.shape(x)[0]),
        _full_axes(axes, tree),
        tree,
        is_leaf=_is_none,
    )
    if len(sizes) > 1:
        raise ValueError(f"batched leaves disagree on the batch size: {sorted(sizes)}")
    return sizes.pop() if sizes else None


def grid(params: ControllerParams, **values: Any) -> ControllerParams:
    """The Cartesian product of parameter values as one batched :class:`ControllerParams`.

    ``grid(p, safe_distance=[0.3, 0.7], rotation_step=[0.1, 0.2, 0.3])`` has batch size 6, with
    the last name varying fastest; every leaf gets a leading batch axis (scalars are cheap). A
    name is a field of ControllerParams or a traced field of its ``settings`` (a method's own).
    """
    names = list(values)
    combos = list(itertools.product(*[np.asarray(values[k]).tolist() for k in names]))
    settings = params.settings
    own = set(traced_fields(settings))
    shared = {f.name for f in dataclasses.fields(params)} - {"settings"}
    unknown = set(names) - shared - own
    if unknown:
        raise ValueError(f"grid: no parameter or setting named {sorted(unknown)} (valid: {sorted(shared | own)})")

    def column(field: str, leaf: Any) -> jax.Array:
        leaf = jnp.asarray(leaf)
        if field in values:
            col = jnp.asarray([c[names.index(field)] for c in combos], leaf.dtype)
            return jnp.broadcast_to(col.reshape((-1,) + (1,) * leaf.ndim), (len(combos),) + leaf.shape)
        return jnp.broadcast_to(leaf, (len(combos),) + leaf.shape)

    out = {name: column(name, getattr(params, name)) for name in shared}
    if settings is not None:
        out["settings"] = replace(settings, **{name: column(name, getattr(settings, name)) for name in own})
    return ControllerParams(**out)


def cpu_device_per_core() -> bool:
    """Give JAX one CPU device per CPU this process may use (``os.sched_getaffinity``), so that
    :func:`device_mesh` lays a batch over all of them; returns whether it set the count.

    XLA:CPU runs one program on about one core (measured: the Fig. 5 rollout at batch 4,096 ran
    1.5× faster as two devices than as one on 2 cores; docs/performance.md#a-cpu-device-per-core),
    so on a CPU the batch is better sharded like any multi-device batch. Call it right after
    ``import jax``, before any JAX operation. It leaves alone a count you chose
    (``JAX_NUM_CPU_DEVICES``, ``jax_num_cpu_devices``, or ``--xla_force_host_platform_device_count``
    in ``XLA_FLAGS``) and a JAX whose backend has already started. Several processes on one host
    (``jax.distributed``) should each be pinned to their own CPUs, or they oversubscribe them.
    """
    chosen = jax.config.jax_num_cpu_devices != -1 or "xla_force_host_platform_device_count" in os.environ.get(
        "XLA_FLAGS", ""
    )
    if chosen:
        return False
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    try:
        jax.config.update("jax_num_cpu_devices", cpus)
    except RuntimeError:  # JAX refuses once its backend has started
        return False
    return True


def device_mesh(devices: list | None = None) -> Mesh:
    """A 1-D mesh named "batch" over ``devices`` (default: every device of every process)."""
    devices = jax.devices() if devices is None else devices
    return Mesh(np.asarray(devices), (BATCH_AXIS,))


def initialize_distributed(**kwargs: Any) -> None:
    """Join a multi-host run: :func:`jax.distributed.initialize` (arguments passed through).

    Afterwards :func:`device_mesh` spans the devices of all processes; every process calls
    :func:`batch_rollout` with the same batch, and each computes its devices' share.
    """
    jax.distributed.initialize(**kwargs)


def compiled_rollout(method, keep_trajectory: bool, scene_axes: Any, params_axes: Any) -> Callable:
    """The jitted ``vmap`` of :func:`~jaxposture.rollout.rollout` that :func:`batch_rollout` runs
    (call it, or ``.lower(scene, params).compile()``), cached per method, record and axes. A name
    is looked up here, so a method registered anew under an old name gets a program of its own."""
    return _compiled(methods.get(method), keep_trajectory, scene_axes, params_axes)


@functools.lru_cache(maxsize=64)
def _compiled(method: methods.Method, keep_trajectory: bool, scene_axes: Any, params_axes: Any) -> Callable:
    def one(scene, params):
        return rollout(scene, params, method=method, keep_trajectory=keep_trajectory)

    return compiling.jit(jax.vmap(one, in_axes=(scene_axes, params_axes)))


def _hashable_axes(axes: Any) -> Any:
    try:
        hash(axes)
        return axes
    except TypeError:  # e.g. a dict prefix: freeze it through its treedef and leaves
        raise TypeError("scene_axes / params_axes must be hashable (use None, 0, or the pytree classes)") from None


def _take(tree: Any, axes: Any, start: int, size: int, total: int) -> Any:
    """Rows start … start+size of the batched leaves, padded by repeating the last row."""
    index = np.minimum(np.arange(start, start + size), total - 1)
    return jax.tree.map(
        lambda ax, x: x if ax is None or x is None else jnp.asarray(x)[index],
        _full_axes(axes, tree),
        tree,
        is_leaf=_is_none,
    )


def place(tree: Any, axes: Any, mesh: Mesh | None) -> Any:
    """Batched leaves (``axes`` 0) laid out over the mesh's batch axis; shared leaves replicated."""
    if mesh is None or mesh.size == 1:
        return tree

    def put(ax, x):
        if x is None:  # an absent optional field (e.g. no joint limits)
            return None
        x = np.asarray(x)
        spec = PartitionSpec() if ax is None else PartitionSpec(BATCH_AXIS)
        sharding = NamedSharding(mesh, spec)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(put, _full_axes(axes, tree), tree, is_leaf=_is_none)


def place_evenly(tree: Any, axes: Any, mesh: Mesh | None = None) -> Any:
    """:func:`place` over ``mesh`` (default: this process's devices) when the batch divides
    evenly over it; otherwise the tree as it is (one device runs it all)."""
    mesh = device_mesh(jax.local_devices()) if mesh is None else mesh
    return place(tree, axes, mesh) if batch_size(tree, axes) % mesh.size == 0 else tree


def _gather(tree: Any) -> Any:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
    return jax.tree.map(np.asarray, tree)


MEMORY_SHARE = 0.25  # of a device's memory (available_bytes) one compiled call may use, per device


def program_bytes(compiled: Any) -> int:
    """Peak bytes of a compiled program by XLA's memory analysis: arguments, outputs and temporaries."""
    m = compiled.memory_analysis()
    m = m[0] if isinstance(m, (list, tuple)) else m
    return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes)


def available_bytes(mesh: Mesh | None = None) -> int:
    """Memory ONE device of the mesh has, as :func:`program_bytes` counts a sharded program (per
    device): an accelerator's own limit, or this host's available memory shared by the mesh's
    CPU devices on this host."""
    devices = list(mesh.devices.flat) if mesh is not None else jax.local_devices()
    stats = devices[0].memory_stats() if devices[0].platform != "cpu" else None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"])
    try:
        with open("/proc/meminfo") as f:
            info = {line.split(":")[0]: line.split()[1] for line in f}
        host = int(info["MemAvailable"]) * 1024
    except (OSError, KeyError, ValueError):
        host = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return host // max(1, sum(d.process_index == jax.process_index() for d in devices))


def batch_rollout(
    scene: Scene,
    params: ControllerParams,
    *,
    scene_axes: Any = None,
    params_axes: Any = 0,
    method: str = "posture",
    keep_trajectory: bool = False,
    chunk_size: int | None = None,
    mesh: Mesh | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Summary, Trajectory | None]:
    """Roll out a batch of episodes; results as NumPy arrays with a leading batch axis B.

    Args:
      scene, params: pytrees; leaves marked 0 in ``scene_axes`` / ``params_axes`` carry a
        leading batch axis of a common size B.
      method: null-space method (static).  keep_trajectory: also return per-step records
        (memory B × T); the default keeps only the :class:`Summary` per episode.
      chunk_size: episodes per compiled call, rounded up to a multiple of the device count;
        by default all of B, or as many as use at most :data:`MEMORY_SHARE` of each device's
        memory (:func:`available_bytes`) by XLA's own account of the program (:func:`program_bytes`).
      mesh: devices to shard each chunk over (default: all devices).
      progress: called as ``progress(done, total)`` after each chunk.
    """
    total = batch_size(scene, scene_axes)
    p_total = batch_size(params, params_axes)
    if total is None and p_total is None:
        raise ValueError("nothing is batched: mark a leading batch axis with scene_axes or params_axes")
    if total is not None and p_total is not None and total != p_total:
        raise ValueError(f"scene batch {total} and params batch {p_total} differ")
    total = total if total is not None else p_total
    mesh = device_mesh() if mesh is None else mesh
    devices = mesh.size
    chunk = total if chunk_size is None else min(chunk_size, total)
    chunk = math.ceil(chunk / devices) * devices
    fn = compiled_rollout(method, keep_trajectory, _hashable_axes(scene_axes), _hashable_axes(params_axes))

    def program(chunk):
        s = place(_take(scene, scene_axes, 0, chunk, total), scene_axes, mesh)
        p = place(_take(params, params_axes, 0, chunk, total), params_axes, mesh)
        return fn.lower(s, p).compile()

    run = program(chunk)
    if chunk_size is None:  # chunked automatically: one call may use a share of the memory
        need, budget = program_bytes(run), MEMORY_SHARE * available_bytes(mesh)
        if need > budget:
            chunk = max(devices, int(chunk * budget / need) // devices * devices)
            run = program(chunk)
    parts = []
    for start in range(0, total, chunk):
        s = place(_take(scene, scene_axes, start, chunk, total), scene_axes, mesh)
        p = place(_take(params, params_axes, start, chunk, total), params_axes, mesh)
        out = _gather(run(s, p))
        keep = min(chunk, total - start)
        parts.append(jax.tree.map(lambda x, keep=keep: x[:keep], out))
        if progress is not None:
            progress(start + keep, total)
    summary = jax.tree.map(lambda *xs: np.concatenate(xs), *[p[0] for p in parts])
    trajectory = None
    if keep_trajectory:
        trajectory = jax.tree.map(lambda *xs: np.concatenate(xs), *[p[1] for p in parts])
    return Summary(*summary), trajectory
