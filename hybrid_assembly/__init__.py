"""hybrid-assembly: hybrid trajectory and force learning for robotic assembly on MJX.

A JAX reimplementation of Wang, Beltran-Hernandez, Wan and Harada, "Robotic Imitation of
Human Assembly Skills Using Hybrid Trajectory and Force Learning" (ICRA 2021).
"""

import contextlib as _contextlib
import io as _io
import os as _os
import sys as _sys

from hybrid_assembly import _xla

_xla.apply()

from hybrid_assembly import compat as _compat  # noqa: E402

_compat.apply()  # Brax's trainers on JAX >= 0.10 (see compat.py)

# MuJoCo picks its OpenGL backend when it is first imported (just below). Without a display only
# off-screen EGL (or OSMesa) can render (deploy run --video); choose EGL unless told otherwise.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

# mujoco.mjx prints "Failed to import warp" on import where the optional Warp backend is
# absent (it always is here: we use MJX's JAX implementation). Keep any other output.
_buf = _io.StringIO()
with _contextlib.redirect_stdout(_buf):
    import mujoco.mjx  # noqa: E402,F401
_sys.stdout.write("".join(line for line in _buf.getvalue().splitlines(True) if "warp" not in line.lower()))

# envs/ and experiments/ sit beside this package in the source tree and are installed as
# hybrid_assembly.envs / hybrid_assembly.experiments (pyproject's package-dir). From a source
# checkout that is on sys.path without being installed (PYTHONPATH=. on the GPU image), map them
# the same way; an installed wheel has them inside the package and skips this.
_src = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if (_os.path.isfile(_os.path.join(_src, "pyproject.toml")) and _os.path.isdir(_os.path.join(_src, "envs"))
        and not _os.path.isdir(_os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "envs"))):
    __path__.append(_src)  # noqa: F821  (the package's own search path)

enable_compilation_cache = _xla.enable_compilation_cache  # JAX's persistent cache (the CLI turns it on)

__version__ = "0.1.0"
