"""Exported policy bundles: what a trained run hands to deployment.

A bundle is a folder::

    bundle.json      format + version, the env config (action space, gain ranges, controller,
                     fail-safe, rates, scene), framework, sub-goal period, network shapes,
                     observation normalisation, the reference trajectory (``recorded``), the
                     SHA-256 of policy.msgpack, and provenance (run, seed, command, evaluation)
    policy.msgpack   actor parameters, skill parameters and normaliser statistics (flax msgpack)

:func:`load` rebuilds the networks from the JSON alone (no training code, no optimiser, no
replay), verifies the digest and every array shape before returning, and never half-loads:
a corrupt, partial or mismatched bundle raises :class:`BundleError` saying what is wrong.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, struct

from hybrid_assembly import configs
from hybrid_assembly.imitation import guidance
from hybrid_assembly.imitation import skill as skill_lib
from hybrid_assembly.imitation.skill import SkillConfig, SkillPolicy
from hybrid_assembly.learning.policy import Policy
from hybrid_assembly.robot import action_spaces

FORMAT = "hybrid-assembly-bundle"
VERSION = 2


class BundleError(ValueError):
    """A bundle cannot be loaded or does not fit (the message says what differs)."""


@struct.dataclass
class Bundle:
    """A loaded policy: everything deployment needs, as pytrees plus static metadata."""

    policy: Policy
    """Normaliser + actor: the object training acted with."""
    skill: SkillPolicy | None
    reference: jax.Array | None
    meta: dict = struct.field(pytree_node=False)
    world_overrides: tuple = struct.field(pytree_node=False, default=())
    """``(field, value)`` pairs applied to :attr:`world_config` (``deploy run --set``): the cell
    deployed on differs from the trained one (another clearance, a wider start range)."""

    def with_world(self, overrides: dict) -> "Bundle":
        """This bundle deployed on a cell with env config ``overrides`` (dotted paths, as
        ``--set``); the policy and its training config are unchanged. Raises ``ValueError`` for
        an unknown field or a bad value."""
        freeze = lambda v: tuple(map(freeze, v)) if isinstance(v, (list, tuple)) else v  # noqa: E731 (static: hashable)
        b = self.replace(world_overrides=self.world_overrides + tuple((k, freeze(v)) for k, v in overrides.items()))
        b.world_config  # noqa: B018  (validates the overrides now)
        return b

    @property
    def env_config(self):
        from hybrid_assembly.envs import insertion as env_lib

        return configs.from_dict(env_lib.InsertionConfig, self.meta["env"], "bundle.json:env")

    @property
    def world_config(self):
        """The env config of the cell the bundle is deployed on: its training config on the
        nominal cell (a real cell is what it is; the uncertainty the policy was trained under is
        a training distribution, :mod:`hybrid_assembly.envs.uncertainty`)."""
        import dataclasses

        from hybrid_assembly.envs import uncertainty

        cfg = dataclasses.replace(self.env_config, uncertainty=uncertainty.NOMINAL)
        return configs.override(cfg, dict(self.world_overrides)) if self.world_overrides else cfg

    @property
    def framework(self) -> str:
        return self.meta["framework"]

    @property
    def subgoal_every(self) -> int:
        return int(self.meta["subgoal_every"])

    @property
    def subgoal_clip(self) -> bool:
        """Whether the trajectory level clips its target to the box between pose and goal
        (``TrainConfig.subgoal_clip``; bundles written before it existed: False)."""
        return bool(self.meta.get("subgoal_clip", False))

    def act(self, obs: jax.Array) -> jax.Array:
        """The deterministic SAC action ``tanh(mean)`` for raw observation(s)."""
        return self.policy.act(obs)


def _digest(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def write(out: pathlib.Path, *, env_config, framework: str, subgoal_every: int, policy: Policy,
          skill_policy: SkillPolicy | None, reference: np.ndarray | None, provenance: dict, lead: float = 1.0,
          model_sha256: str | None = None, subgoal_clip: bool = False) -> pathlib.Path:
    """Write a bundle folder (see module doc) for one (unbatched) ``policy``; returns it."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    blob_tree = jax.tree.map(np.asarray, jax.device_get(policy.arrays()))
    if skill_policy is not None:
        blob_tree["skill"] = skill_lib.to_tree(skill_policy)
    blob = serialization.to_bytes(blob_tree)
    meta = {
        "format": FORMAT, "version": VERSION,
        "env": configs.to_dict(env_config), "action_space": env_config.action_space,
        "policy_dt": env_config.policy_dt, "control_dt": env_config.control_dt,
        "framework": framework, "subgoal_every": int(subgoal_every),
        "subgoal_clip": bool(subgoal_clip), "lead": float(lead), "model_sha256": model_sha256,
        "actor_hidden": list(policy.hidden), "action_size": int(policy.action_size), "obs_size": policy.obs_size,
        "normalize_obs": bool(policy.normalize),
        "skill": None if skill_policy is None else dataclasses.asdict(skill_policy.config),
        "reference": None if reference is None else np.asarray(reference).tolist(),
        "policy_sha256": _digest(blob), "provenance": provenance,
    }
    # Write the blob first and the JSON last, each atomically: a bundle with a JSON is complete.
    tmp = out / "policy.msgpack.tmp"
    tmp.write_bytes(blob)
    tmp.replace(out / "policy.msgpack")
    tmpj = out / "bundle.json.tmp"
    tmpj.write_text(json.dumps(meta, indent=1))
    tmpj.replace(out / "bundle.json")
    return out


def read_meta(path: pathlib.Path) -> dict:
    """``bundle.json`` of a bundle folder, checked for format and version."""
    path = pathlib.Path(path)
    f = path / "bundle.json"
    if not f.exists():
        raise BundleError(f"{path} is not a policy bundle (no bundle.json); make one with hybrid-assembly export RUN_DIR")
    try:
        meta = json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise BundleError(f"{f} is not valid JSON ({e}); the bundle is corrupt") from None
    if meta.get("format") != FORMAT:
        raise BundleError(f"{f}: format {meta.get('format')!r} is not {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise BundleError(f"{f}: bundle format version {meta.get('version')} differs from this code's {VERSION}")
    missing = [k for k in ("env", "framework", "subgoal_every", "actor_hidden", "action_size", "obs_size",
                           "normalize_obs", "policy_sha256") if k not in meta]
    if missing:
        raise BundleError(f"{f}: missing fields {missing}; the bundle is partial")
    return meta


def load(path: pathlib.Path) -> Bundle:
    """Load and verify a bundle folder (digest, shapes, configs); raises :class:`BundleError`."""
    path = pathlib.Path(path)
    meta = read_meta(path)
    blob_file = path / "policy.msgpack"
    if not blob_file.exists():
        raise BundleError(f"{path}: policy.msgpack is missing; the bundle is partial")
    blob = blob_file.read_bytes()
    if _digest(blob) != meta["policy_sha256"]:
        raise BundleError(f"{blob_file}: SHA-256 does not match bundle.json (corrupt or replaced file)")
    pmeta = {"hidden": meta["actor_hidden"], "action_size": meta["action_size"], "normalize": meta["normalize_obs"]}
    shapes = Policy.init(jax.random.PRNGKey(0), int(meta["obs_size"]), int(meta["action_size"]),
                         tuple(meta["actor_hidden"]), bool(meta["normalize_obs"]))
    template: dict = jax.tree.map(np.asarray, shapes.template())
    scfg = None
    if meta.get("skill") is not None:
        try:
            scfg = configs.from_dict(SkillConfig, meta["skill"], "bundle.json:skill")
        except (TypeError, ValueError) as e:
            raise BundleError(str(e)) from None
        template["skill"] = skill_lib.tree_template(scfg)
    try:
        raw = serialization.msgpack_restore(blob)
        tree = serialization.from_state_dict(template, raw)
    except Exception as e:  # noqa: BLE001  (msgpack and flax raise many types)
        raise BundleError(f"{blob_file}: cannot be read as this bundle's parameters ({e})") from None
    for (kp, want), got in zip(jax.tree_util.tree_leaves_with_path(template), jax.tree_util.tree_leaves(tree)):
        if np.shape(want) != np.shape(got):
            raise BundleError(f"{blob_file}: {jax.tree_util.keystr(kp)} has shape {np.shape(got)}, bundle.json implies "
                              f"{np.shape(want)}")
    pol = None
    if scfg is not None:
        s = tree["skill"]
        pol = skill_lib.from_tree(s, scfg)
    ref = None if meta.get("reference") is None else jnp.asarray(meta["reference"], jnp.float32)
    policy = Policy.from_arrays(jax.tree.map(jnp.asarray, {k: tree[k] for k in ("actor", "obs_mean", "obs_std")}), pmeta)
    b = Bundle(policy=policy, skill=pol, reference=ref, meta=meta)
    try:
        ecfg = b.env_config  # validates the env config now, not at first use
        want_act = action_spaces.get_action_space(ecfg.action_space).size
    except (TypeError, ValueError, KeyError) as e:
        raise BundleError(f"{path}: env config: {e}") from None
    if want_act != int(meta["action_size"]):
        raise BundleError(f"{path}: bundle.json's env config names action space {ecfg.action_space} ({want_act} "
                          f"actions) but the policy outputs {meta['action_size']}; the bundle is inconsistent")
    return b


def label(path: pathlib.Path) -> str:
    """A bundle's short name: its folder's, or its run's folder's for ``RUN/bundle``."""
    path = pathlib.Path(path).resolve()
    return path.name if path.name != "bundle" else path.parent.name


def load_init_policy(path: pathlib.Path) -> Policy:
    """The policy of the bundle at ``path`` as the start of a training run (``train --set
    init_policy=BUNDLE``; another task's policy is accepted here); a missing or bad bundle is a
    :class:`~hybrid_assembly.learning.checkpoints.RunError` naming the field."""
    from hybrid_assembly.learning import checkpoints

    try:
        return load(path).policy
    except (BundleError, FileNotFoundError) as e:
        raise checkpoints.RunError(f"init_policy: {e}") from None


def export_run(run_dir: pathlib.Path, out: pathlib.Path | None = None, seed: int | None = None,
               log=print, epoch: int | str = "last") -> pathlib.Path:
    """Export one seed of one evaluated policy of a training run as a bundle (default ``RUN_DIR/bundle``).

    ``epoch``: ``"last"`` (default) the latest checkpoint, the final policy of a finished run;
    an epoch number (a policy snapshot or a checkpoint; 0 is the initial policy); or ``"best"``,
    the evaluated epoch with the best evaluation (success, then return), the initial policy
    included (a selection on the evaluation's starts: its figure there is not a held-out one). ``seed`` picks one of the run's vmapped seeds; by default the one with the best
    evaluation at that epoch. The evaluation starts used for this choice are the trainer's
    (``train.eval_keys``), so the bundle's ``deploy eval`` starts (other keys) give an
    unbiased figure for the chosen policy.

    Export copies what the run saved (the policy item or snapshot, ``skill/``, the reference
    file) and checks it; it builds no trainer. A run folder of an older version that lacks one
    of these is a :class:`BundleError` naming ``hybrid-assembly checkpoint migrate``
    (:mod:`hybrid_assembly.learning.migrate`).
    """
    from hybrid_assembly.envs import cell
    from hybrid_assembly.learning import checkpoints, runs, train

    run_dir = pathlib.Path(run_dir)
    cfg, run_meta = runs.read_config(run_dir)
    ckpts = checkpoints.checkpoint_epochs(run_dir)
    if not ckpts:
        raise BundleError(f"{run_dir} has no checkpoint to export yet")
    # Every evaluated epoch left a policy snapshot (the initial policy's epoch 0 included); the
    # full checkpoints on disk hold their policies too.
    on_disk = sorted(set(ckpts) | set(checkpoints.snapshot_epochs(run_dir)))
    seeds = [cfg.seed + i for i in range(cfg.num_seeds)]
    if seed is not None and seed not in seeds:
        raise BundleError(f"seed {seed} is not in this run (seeds {seeds})")
    history = checkpoints.checkpoint_meta(run_dir, ckpts[-1])[1].get("history", [])
    evals = [r for r in history if not np.isnan(r["eval_success"]) and r["epoch"] in on_disk
             and (seed is None or r["seed"] == seed)]
    score = lambda r: (r["eval_success"], r["eval_return"], r["epoch"])
    if epoch == "best":
        best = max(evals, key=score) if evals else None
        epoch = int(best["epoch"]) if best else on_disk[-1]
    elif epoch == "last":
        epoch = ckpts[-1]
    elif isinstance(epoch, int) or (isinstance(epoch, str) and epoch.isdigit()):
        epoch = int(epoch)
        if epoch not in on_disk:
            raise BundleError(f"{run_dir} has no checkpoint or policy snapshot of epoch {epoch} (on disk: {on_disk})")
    else:
        raise BundleError(f"epoch must be 'best', 'last' or an epoch number, got {epoch!r}")
    evals = [r for r in evals if r["epoch"] == epoch]
    if seed is None:
        seed = int(max(evals, key=score)["seed"]) if evals else seeds[0]
    i = seeds.index(seed)
    # The trajectory level as the run saved it (its skill, its reference) and the checkpoint's
    # own policy item or snapshot: a copy, no trainer, no demonstrations.
    migrate_hint = f"run `hybrid-assembly checkpoint migrate {run_dir}` once to bring it up to date"
    method = guidance.SKILL_METHOD.get(cfg.framework)
    skill_dir = run_dir / "skill"
    if method is not None and not (skill_dir / "skill.msgpack").exists():
        raise BundleError(f"{run_dir} has no skill/ folder, which its {cfg.framework} policy needs")
    pol = skill_lib.load(skill_dir) if method is not None else None
    reference = None
    if guidance.TABLE[cfg.framework].needs_reference:
        ref_file = run_dir / train.REFERENCE_FILE
        if not ref_file.exists():
            raise BundleError(f"{run_dir} has no {train.REFERENCE_FILE} (written by an older version); {migrate_hint}")
        reference = np.load(ref_file)
    try:
        _, policies, pmeta = checkpoints.load_policies(run_dir, epoch)
    except checkpoints.RunError as e:
        raise BundleError(f"{e}; {migrate_hint}") from None
    policy = jax.tree.map(lambda x: x[i], policies)
    lead, env_steps = float(pmeta["lead"]), int(pmeta["env_steps"][i])
    latest = epoch
    ev = next((r for r in evals if r["seed"] == seed), None)
    out = pathlib.Path(out) if out else run_dir / "bundle"
    write(out, env_config=cfg.env, framework=cfg.framework, subgoal_every=cfg.subgoal_every, policy=policy,
          skill_policy=pol, reference=reference, lead=lead, model_sha256=cell.model_digest(cfg.env.scene),
          subgoal_clip=cfg.subgoal_clip,
          provenance={"run_dir": str(run_dir), "epoch": int(latest), "seed": seed,
                      "env_steps": env_steps, "train_command": run_meta.get("command", {}),
                      "train_config": configs.to_dict(cfg), "environment": run_meta.get("environment", {}),
                      "uncertainty": configs.to_dict(cfg.env.uncertainty),
                      "last_eval": ev})
    log(f"exported seed {seed} of {run_dir} (epoch {latest}) to {out}")
    return out
