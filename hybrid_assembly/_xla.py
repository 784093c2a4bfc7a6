"""XLA flags this package needs, applied before JAX starts its backend.

XLA's CPU fusion emitters make the many small gathers and scatters of MJX's tree passes run
about 50x slower on jaxlib 0.10 (a 6-joint chain: 1.3 ms vs 15 us per ``mjx.kinematics`` at
batch 64 on 2 cores), so we turn them off there. jaxlib 0.11 no longer knows the flag (and
XLA aborts on unknown flags), so it is only set for jaxlib 0.10. Set
``HYBRID_ASSEMBLY_KEEP_XLA_FLAGS=1`` to leave ``XLA_FLAGS`` untouched.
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


def apply() -> None:
    if os.environ.get("HYBRID_ASSEMBLY_KEEP_XLA_FLAGS") or _jaxlib_version() >= (0, 11):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    for f in CPU_FLAGS:
        name = f.split("=")[0]
        if name not in flags:
            flags = (flags + " " + f).strip()
    os.environ["XLA_FLAGS"] = flags
