import mujoco
from hybrid_assembly.envs.l_insertion import scene

from hybrid_assembly.paths import ASSETS_DIR


def test_shipped_mjcf_is_the_default_scene():
    path = ASSETS_DIR / "ur3e_l_insertion.xml"
    assert path.read_text() == scene.scene_xml(scene.SceneConfig()), "run: python scripts/export_assets.py"
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nq == 6 and m.npair == len(scene.CONTACT_PAIRS)
