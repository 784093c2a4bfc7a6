"""Compiled programs that a warm start loads instead of tracing again.

JAX's persistent compilation cache saves XLA's compile, not the Python tracing and lowering
that come before it: for the training epoch and the evaluation (each traces the 25-tick MJX
scan) that is most of a warm start's wait. Here a program is traced and lowered once, exported
with :mod:`jax.export` over its flattened arguments and stored beside the compilation cache
(``<cache>/programs/<name>-<key>.jaxexport``, with the output's tree structure); a later
process with the same key deserializes the module instead of tracing, and XLA's compile of it
is then a cache load.

Every compile goes through the exported module, the first as well as the later ones, so a run
and its resume, or two runs of one sweep, always run the same executable. The key covers what
the module depends on: the caller's key (the program config and the trajectory level's
content), this package's source (every ``.py`` file of it and of its envs), the versions of
JAX, jaxlib, MuJoCo, MJX, Brax, Flax and Optax, the backend, the devices, and the arguments'
tree, shapes, dtypes and shardings. Without a cache folder (``HYBRID_ASSEMBLY_COMPILATION_CACHE=0``),
or where export fails (a custom call without a stability guarantee, say), the program is
compiled straight from the jitted function and that is said once.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import pickle
import re
import time
from collections.abc import Callable
from typing import Any

import jax

FORMAT = 1
"""Layout of the stored files; part of the key."""


def folder() -> pathlib.Path | None:
    """Where exported programs are kept: ``$HYBRID_ASSEMBLY_PROGRAM_DIR``, else ``programs/`` in
    the compilation cache folder in use; None when there is none or
    ``HYBRID_ASSEMBLY_PROGRAM_CACHE=0``."""
    if os.environ.get("HYBRID_ASSEMBLY_PROGRAM_CACHE", "1") == "0":
        return None
    if os.environ.get("HYBRID_ASSEMBLY_PROGRAM_DIR"):
        return pathlib.Path(os.environ["HYBRID_ASSEMBLY_PROGRAM_DIR"])
    path = jax.config.jax_compilation_cache_dir
    return pathlib.Path(path) / "programs" if path else None


def _describe(x) -> str:
    sh = getattr(x, "sharding", None)
    return f"{getattr(x, 'shape', ())}:{getattr(x, 'dtype', type(x).__name__)}:{sh}"


_SOURCE: list[str] = []


def source_digest() -> str:
    """A digest of the code a program is traced from: every ``.py`` file of this package and of
    its envs, and the versions of the libraries that trace into it (computed once)."""
    if not _SOURCE:
        import importlib.metadata as md

        import hybrid_assembly
        from hybrid_assembly import envs

        h = hashlib.sha256()
        roots = sorted({pathlib.Path(hybrid_assembly.__file__).parent, pathlib.Path(envs.__file__).parent})
        for root in roots:
            for f in sorted(root.rglob("*.py")):
                h.update(str(f.relative_to(root)).encode())
                h.update(f.read_bytes())
        for dist in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax"):
            try:
                h.update(f"{dist}={md.version(dist)}".encode())
            except md.PackageNotFoundError:
                h.update(f"{dist}=none".encode())
        _SOURCE.append(h.hexdigest())
    return _SOURCE[0]


def key_of(name: str, key: str, args: tuple) -> str:
    """The stored program's key (see the module docstring for what it covers)."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    # Static fields of some nodes (MJX's model arrays) print as objects at an address: drop it.
    tree_s = re.sub(r" at 0x[0-9a-fA-F]+", "", str(tree))
    h = hashlib.sha256()
    for part in (FORMAT, name, key, source_digest(), jax.default_backend(),
                 [d.device_kind for d in jax.devices()], tree_s, [_describe(x) for x in leaves]):
        h.update(repr(part).encode())
    return h.hexdigest()[:24]


def _export(jitted: Callable, args: tuple):
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    holder = []

    def flat(*xs):
        out = jitted(*jax.tree_util.tree_unflatten(in_tree, xs))
        out_leaves, out_tree = jax.tree_util.tree_flatten(out)
        holder.append(out_tree)
        return out_leaves

    shardings = [getattr(x, "sharding", None) for x in leaves]
    flat_jit = jax.jit(flat, in_shardings=shardings) if all(s is not None for s in shardings) else jax.jit(flat)
    exp = jax.export.export(flat_jit)(*leaves)
    return exp, holder[-1]


def _save(path: pathlib.Path, exp, out_tree) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(pickle.dumps({"module": bytes(exp.serialize()), "out_tree": out_tree}))
    tmp.replace(path)  # whole or not at all: processes of a parallel sweep may write the same key


def _load(path: pathlib.Path):
    d = pickle.loads(path.read_bytes())
    return jax.export.deserialize(bytearray(d["module"])), d["out_tree"]


def compile(name: str, jitted: Callable, args: tuple, key: str, donate: bool = False,
            log: Callable[[str], None] | None = None) -> tuple[Callable, str]:
    """``jitted`` compiled for ``args``, through its exported module (loaded when one with the
    same key is stored, else exported and stored). Returns ``(run, how)``: ``run(*args)`` gives
    the jitted function's output, ``how`` is ``"loaded"``, ``"exported"`` or ``"traced"`` (no
    cache folder, or export failed). ``donate`` donates every argument's buffers."""
    store = folder()
    exp = out_tree = None
    how = "traced"
    if store is not None:
        path = store / f"{name}-{key_of(name, key, args)}.jaxexport"
        if path.exists():
            try:
                exp, out_tree = _load(path)
                how = "loaded"
            except Exception as e:  # noqa: BLE001 - a damaged or foreign file: export again
                if log:
                    log(f"  (stored {name} program unreadable, {type(e).__name__}: exporting it again)")
        if exp is None:
            try:
                exp, out_tree = _export(jitted, args)
                _save(path, exp, out_tree)
                how = "exported"
            except Exception as e:  # noqa: BLE001 - export refuses some programs; compile as before
                if log:
                    log(f"  ({name}: not exported, {type(e).__name__}: {str(e).splitlines()[0][:160]}; traced instead)")
                exp = None
    leaves = jax.tree_util.tree_leaves(args)
    if exp is not None:
        try:
            call = jax.jit(exp.call, donate_argnums=tuple(range(len(leaves))) if donate else ())
            compiled = call.lower(*leaves).compile()
        except Exception as e:  # noqa: BLE001 - e.g. a module stored for other devices' shardings
            if log:
                log(f"  ({name}: the exported module did not compile, {type(e).__name__}: "
                    f"{str(e).splitlines()[0][:160]}; traced instead)")
            exp, how = None, "traced"
    if exp is None:
        return jitted.lower(*args).compile(), how

    def run(*a: Any):
        return jax.tree_util.tree_unflatten(out_tree, compiled(*jax.tree_util.tree_leaves(a)))

    return run, how


def timed_compile(name: str, jitted: Callable, args: tuple, key: str, donate: bool = False,
                  log: Callable[[str], None] = print, label: str | None = None) -> Callable:
    """:func:`compile`, logging how long it took and whether the module was loaded."""
    t = time.perf_counter()
    run, how = compile(name, jitted, args, key, donate=donate, log=log)
    note = {"loaded": " (module loaded, no tracing)", "exported": "", "traced": ""}[how]
    log(f"  {label or name} compiled in {time.perf_counter() - t:.0f} s{note}")
    return run
