"""Write the default L-insertion cell as MJCF to assets/ (for viewers and other simulators).

The env builds its model from ``envs.l_insertion.scene.SceneConfig`` at load time; this file
is the default configuration's output, kept in sync by ``tests/test_assets.py``.
Run: ``python scripts/export_assets.py``.
"""

import pathlib

from hybrid_assembly.envs.l_insertion import scene

from hybrid_assembly.paths import ASSETS_DIR

OUT = pathlib.Path(ASSETS_DIR) / "ur3e_l_insertion.xml"

if __name__ == "__main__":
    OUT.write_text(scene.scene_xml(scene.SceneConfig()))
    print(f"wrote {OUT}")
