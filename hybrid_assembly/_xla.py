"""XLA flags this package needs, applied before JAX starts its backend.

XLA's CPU fusion emitters make the many small gathers and scatters of MJX's tree passes run
about 50x slower on jaxlib 0.10 (a 6-joint chain: 1.3 ms vs 15 us per ``mjx.kinematics`` at
batch 64 on 2 cores), so we turn them off there. jaxlib 0.11 no longer knows the flag (and
XLA aborts on unknown flags), so it is only set for jaxlib 0.10. Set
``HYBRID_ASSEMBLY_KEEP_XLA_FLAGS=1`` to leave ``XLA_FLAGS`` untouched.

For the CLI's commands the host's cores also become JAX CPU devices
(``--xla_force_host_platform_device_count``, one per core the process may use, unless
``XLA_FLAGS`` sets it): MJX at a small batch runs on one
thread, so a CPU training run shards its envs and evaluation episodes over these devices as it
would over GPUs (:func:`hybrid_assembly.learning.train.make_mesh`). On 2 cores this halves the
evaluation's time (64 robust episodes: about 40-90 s against 140-300 s). A GPU host is
unaffected: its default devices are the GPUs.
"""

from __future__ import annotations

import os

CPU_FLAGS = ("--xla_cpu_use_fusion_emitters=false",)


def _jaxlib_version() -> tuple[int, ...]:
    try:
        import importlib.metadata as md

        return tuple(int(x) for x in md.version("jaxlib").split(".")[:2])
    except Exception:  # noqa: BLE001
        return (0, 0)


HOST_DEVICES_FLAG = "--xla_force_host_platform_device_count"


def host_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def apply(host_devices: bool = False) -> None:
    """Set this package's ``XLA_FLAGS`` (module docstring) before JAX starts its backend; with
    ``host_devices`` (the CLI's commands, not an import of the package, which leaves a user's
    program its one CPU device) also one CPU device per core."""
    if os.environ.get("HYBRID_ASSEMBLY_KEEP_XLA_FLAGS"):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = [f"{HOST_DEVICES_FLAG}={host_cores()}"] if host_devices else []
    if _jaxlib_version() < (0, 11):
        wanted += CPU_FLAGS
    for f in wanted:
        name = f.split("=")[0]
        if name not in flags:
            flags = (flags + " " + f).strip()
    os.environ["XLA_FLAGS"] = flags


def cache_dir() -> str | None:
    """Where :func:`enable_compilation_cache` keeps compiled programs: ``$JAX_COMPILATION_CACHE_DIR``
    if set, else ``$HYBRID_ASSEMBLY_CACHE_DIR``, else ``$XDG_CACHE_HOME/hybrid-assembly/xla``
    (``~/.cache/...``); None when ``HYBRID_ASSEMBLY_COMPILATION_CACHE=0``."""
    if os.environ.get("HYBRID_ASSEMBLY_COMPILATION_CACHE", "1") == "0":
        return None
    for var in ("JAX_COMPILATION_CACHE_DIR", "HYBRID_ASSEMBLY_CACHE_DIR"):
        if os.environ.get(var):
            return os.environ[var]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "hybrid-assembly", "xla")


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache (every CLI command does, before it compiles).

    The env step and the training epoch take about a minute to compile on the CPU (about two on
    an H100); with the cache a second run of the same program (same shapes and settings: a
    resume, another seed, the next sweep point, the same command again) loads them from disk
    in seconds. Programs compiling in under a second are not stored. Returns the folder, or
    None where disabled (``HYBRID_ASSEMBLY_COMPILATION_CACHE=0``).
    """
    path = path or cache_dir()
    if path is None:
        return None
    import jax

    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return path
