"""The checkpoint store of a training run: orbax checkpoints of the whole training state,
their JSON meta, the seeds' policies, and the policy snapshots of evaluated epochs.

Inside a run directory (:mod:`hybrid_assembly.learning.runs` writes the rest)::

    checkpoints/N/     orbax CheckpointManager step N (= epochs done), three items:
      state/           the whole TrainState (actor, critics, targets, temperature, optimiser
                       states, observation normaliser, replay buffer, env states, RNG keys,
                       counters), a nested dict keyed by the leaves' tree paths (:data:`LAYOUT`)
      meta/            JSON: epoch, wall-clock, history, config, the state's signature, layout
                       and the policy item's meta
      policy/          the seeds' policies (normaliser + actor, leading seed axis)
    policies/epoch_NNNNN.msgpack (+ .json)   the seeds' policies at every evaluated epoch

:func:`save_checkpoint` / :func:`restore_checkpoint` write and read a checkpoint through a
:func:`manager`; :func:`checkpoint_listing`, :func:`load_checkpoint_arrays` and
:func:`load_policies` read one without the run's config or trainer.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import pathlib

import jax
import numpy as np

from hybrid_assembly.learning import train
from hybrid_assembly.learning.policy import Policy


class RunError(RuntimeError):
    """A run directory or one of its checkpoints cannot be started, resumed or read (the message
    says why)."""


def manager(run_dir: pathlib.Path, keep: int):
    """The orbax ``CheckpointManager`` of ``RUN/checkpoints`` (created if missing), keeping the
    latest ``keep`` checkpoints; synchronous saves."""
    import orbax.checkpoint as ocp

    opts = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager((run_dir / "checkpoints").absolute(), options=opts,
                                 item_names=("state", "meta", "policy"))


LAYOUT = "tree_paths"
"""How the state's leaves are stored: a nested dict keyed by the leaves' tree paths
(``sac`` / ``actor_params`` / ``params`` / ``Dense_0`` / ``kernel``). Checkpoints written before
this layout (no ``layout`` in their meta) keyed the leaves by flat index and still restore."""


ADDED_LEAVES = ("env_state.info.truncation",)
"""Train-state leaves newer than some checkpoints. A checkpoint stored before one was added
restores with it zero-filled: each is rewritten by the next env step before anything reads it,
so the resume stays exact. (``env_state.info.truncation``: the env's own truncation flag.)"""


def _stored_leaves(names: list[str], abstract, meta: dict, what: str) -> list[bool]:
    """Which of the state's leaves (``names``, of ``abstract``) the checkpoint with ``meta``
    holds: all of them, or all but some of :data:`ADDED_LEAVES`; a :class:`RunError` otherwise."""
    sig = signature(abstract)
    if meta.get("signature") == sig:
        return [True] * len(names)
    if meta.get("layout") == LAYOUT:
        held = [n not in ADDED_LEAVES for n in names]
        if [x for x, h in zip(sig, held) if h] == meta.get("signature"):
            return held
    raise RunError(f"the checkpoint's state does not have this config's shapes ({what} differ); "
                   "it cannot be resumed with this config")


def _key_name(k) -> str:
    tu = jax.tree_util
    if isinstance(k, tu.GetAttrKey):
        return k.name
    if isinstance(k, tu.DictKey):
        return str(k.key)
    if isinstance(k, tu.SequenceKey):
        return str(k.idx)
    if isinstance(k, tu.FlattenedIndexKey):
        return str(k.key)
    raise TypeError(f"unsupported pytree key {k!r}")


def leaf_names(tree) -> list[str]:
    """The dotted tree-path name of every leaf (``sac.actor_params.params.Dense_0.kernel``), in leaf order."""
    return [".".join(_key_name(k) for k in path) for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def _nest(names, values) -> dict:
    """Leaves as a nested dict keyed by their tree paths; zero-size leaves (empty MJX fields) are
    rebuilt on restore, not stored."""
    out: dict = {}
    for name, x in zip(names, values):
        if not x.size:
            continue
        *head, last = name.split(".")
        node = out
        for part in head:
            node = node.setdefault(part, {})
        node[last] = x
    return out


def _lookup(nested: dict, name: str):
    node = nested
    for part in name.split("."):
        node = node[part]
    return node


def _flatten_nested(nested: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in nested.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        out.update(_flatten_nested(v, name) if isinstance(v, dict) else {name: v})
    return out


def signature(tree) -> list:
    """Shape and dtype of every leaf of ``tree`` (in leaf order), as a checkpoint's meta stores them."""
    return [[list(x.shape), str(x.dtype)] for x in jax.tree_util.tree_leaves(tree)]


def save_checkpoint(mngr, epoch: int, ts, meta: dict, policy: Policy | None = None, lead: float = 1.0) -> None:
    """One checkpoint: the whole train state (item ``state``), the JSON ``meta`` and, as its own
    item, the seeds' policies (``policy``: normaliser + actor, leading seed axis), which
    ``export`` copies into a bundle without building a trainer."""
    import orbax.checkpoint as ocp

    meta = {**meta, "signature": signature(ts), "layout": LAYOUT}
    items = {"state": ocp.args.StandardSave(_nest(leaf_names(ts), jax.tree_util.tree_leaves(ts)))}
    if policy is not None:
        meta["policy"] = {**policy.meta(), "lead": float(lead), "env_steps": np.asarray(ts.env_steps).tolist()}
        items["policy"] = ocp.args.StandardSave(jax.tree.map(np.asarray, policy.arrays()))
    mngr.save(epoch, args=ocp.args.Composite(meta=ocp.args.JsonSave(meta), **items))
    mngr.wait_until_finished()


def read_meta(mngr, epoch: int) -> dict:
    """The JSON meta of a checkpoint (epoch, wall-clock, history, config), without the state."""
    import orbax.checkpoint as ocp

    return mngr.restore(epoch, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]


def restore_checkpoint(mngr, epoch: int, trainer: train.Trainer):
    """``(state, meta)`` of checkpoint ``epoch``: the whole train state, laid out on ``trainer``'s
    shardings (either leaf layout), and the JSON meta; raises :class:`RunError` when the stored
    state does not have the trainer's shapes."""
    import orbax.checkpoint as ocp

    meta = read_meta(mngr, epoch)
    abstract = jax.eval_shape(trainer.init)
    treedef = jax.tree_util.tree_structure(abstract)
    flat = jax.tree_util.tree_leaves(abstract)
    shard = jax.tree_util.tree_leaves(trainer.shardings)
    names = leaf_names(abstract) if meta.get("layout") == LAYOUT else [f"{i:05d}" for i in range(len(flat))]
    held = _stored_leaves(names, abstract, meta, "num_envs, num_seeds, networks, replay_capacity or action space")
    specs = [(n, jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s)) for n, a, s, h in zip(names, flat, shard, held) if h]
    target = _nest([n for n, _ in specs], [x for _, x in specs])
    leaves = mngr.restore(epoch, args=ocp.args.Composite(state=ocp.args.StandardRestore(target)))["state"]
    full = [_lookup(leaves, n) if a.size and h else jax.device_put(np.zeros(a.shape, a.dtype), s)
            for n, a, s, h in zip(names, flat, shard, held)]
    ts = jax.tree_util.tree_unflatten(treedef, full)
    return ts, meta


def restore_tree(mngr, step: int, abstract):
    """``(tree, meta)`` of checkpoint ``step`` for a state of the structure, shapes and dtypes
    of ``abstract`` (``jax.eval_shape`` of its init; placed on the default device): what a run
    without a sharded trainer (robot training) restores. Raises :class:`RunError` when the
    stored state has other shapes."""
    import orbax.checkpoint as ocp

    meta = read_meta(mngr, step)
    names, flat = leaf_names(abstract), jax.tree_util.tree_leaves(abstract)
    held = _stored_leaves(names, abstract, meta, "networks, replay capacity or action space")
    dev = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    specs = [(n, jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=dev)) for n, a, h in zip(names, flat, held) if h]
    target = _nest([n for n, _ in specs], [x for _, x in specs])
    leaves = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target)))["state"]
    full = [_lookup(leaves, n) if a.size and h else np.zeros(a.shape, a.dtype) for n, a, h in zip(names, flat, held)]
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(abstract), full), meta


def save_policy_snapshot(run_dir: pathlib.Path, epoch: int, policies: Policy, lead: float, env_steps) -> pathlib.Path:
    """The seeds' policies at an evaluated epoch, ``RUN/policies/epoch_NNNNN.msgpack`` (+ ``.json``):
    a few hundred kB, so that ``export`` can pick the best evaluated policy of the whole run,
    not only among the full checkpoints kept on disk."""
    from flax import serialization

    folder = pathlib.Path(run_dir) / "policies"
    folder.mkdir(parents=True, exist_ok=True)
    base = folder / f"epoch_{int(epoch):05d}"
    blob = serialization.to_bytes(jax.tree.map(np.asarray, jax.device_get(policies.arrays())))
    meta = {**policies.meta(), "lead": float(lead), "env_steps": np.asarray(env_steps).tolist(), "epoch": int(epoch),
            "sha256": hashlib.sha256(blob).hexdigest()}
    for path, data in ((base.with_suffix(".msgpack"), blob), (base.with_suffix(".json"), json.dumps(meta).encode())):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    return base


def snapshot_epochs(run_dir: pathlib.Path) -> list[int]:
    """Epochs with a policy snapshot (every evaluated epoch, the initial policy's 0 included)."""
    folder = pathlib.Path(run_dir) / "policies"
    return sorted(int(p.stem.split("_")[1]) for p in folder.glob("epoch_*.json")) if folder.is_dir() else []


def seed_policies(cfg: train.TrainConfig, ts) -> Policy:
    """The policies of a run's state, one per vmapped seed (leading axis)."""
    return jax.vmap(lambda t: train.policy_of(cfg, t))(ts)


def checkpoint_epochs(run_dir: pathlib.Path) -> list[int]:
    """The epochs with a checkpoint on disk (ascending), read without the run's config."""
    ck = pathlib.Path(run_dir) / "checkpoints"
    return sorted(int(p.name) for p in ck.iterdir() if p.name.isdigit()) if ck.is_dir() else []


def checkpoint_metadata(run_dir: pathlib.Path, epoch: int | None = None, item: str = "state") -> tuple[int, dict[str, tuple]]:
    """Name -> (shape, dtype) of every stored leaf of a checkpoint's ``item`` (``state`` or
    ``policy``; default epoch: the latest), read from its metadata without loading the arrays or
    building the trainer."""
    import orbax.checkpoint as ocp

    epoch = _pick_epoch(run_dir, epoch)
    path = (pathlib.Path(run_dir) / "checkpoints" / str(epoch) / item).absolute()
    if not path.is_dir():
        raise RunError(f"{run_dir} epoch {epoch} has no {item!r} item (written by an older version)")
    with _quiet_absl():  # the manager keeps its metadata one folder up; orbax warns that the item has none
        meta = ocp.StandardCheckpointer().metadata(path)
    tree = getattr(meta, "item_metadata", meta)
    tree = getattr(tree, "tree", tree)
    out = {n: (tuple(m.shape), str(m.dtype)) for n, m in _flatten_nested(dict(tree)).items()}
    if all(n.isdigit() for n in out):
        log = pathlib.Path(run_dir) / "checkpoints" / str(epoch) / "meta" / "metadata"
        layout = json.loads(log.read_text()).get("layout") if log.exists() else None
        if layout != LAYOUT:
            raise RunError(f"{run_dir} epoch {epoch} was written before checkpoints named their arrays (its "
                           f"{len(out)} arrays are numbered); it still resumes and exports, and a checkpoint "
                           f"written by this version can be listed")
    return epoch, out


def load_checkpoint_arrays(run_dir: pathlib.Path, epoch: int | None = None, prefix: str = "",
                           item: str = "state") -> tuple[int, dict]:
    """Name -> numpy array of the stored leaves whose name starts with ``prefix`` (default: all), read
    without the run's config or trainer: e.g. ``prefix="sac.actor_params"`` for the actor's weights."""
    import orbax.checkpoint as ocp

    epoch, shapes = checkpoint_metadata(run_dir, epoch, item)
    want = {n: v for n, v in shapes.items() if n.startswith(prefix)}
    if not want:
        raise RunError(f"no stored leaf of epoch {epoch} is named {prefix}...; names start with "
                       f"{sorted({n.split('.')[0] for n in shapes})}")
    path = (pathlib.Path(run_dir) / "checkpoints" / str(epoch) / item).absolute()
    sharding = jax.sharding.SingleDeviceSharding(jax.devices("cpu")[0])
    target = _nest(list(want), [jax.ShapeDtypeStruct(s, d, sharding=sharding) for s, d in want.values()])
    args = ocp.args.PyTreeRestore(item=target, restore_args=ocp.checkpoint_utils.construct_restore_args(target),
                                  partial_restore=True)
    with _quiet_absl():
        got = _flatten_nested(ocp.PyTreeCheckpointer().restore(path, args=args))
    return epoch, {n: np.asarray(got[n]) for n in want}


@dataclasses.dataclass(frozen=True)
class StoredArray:
    """One stored leaf of a checkpoint (``checkpoint show``)."""

    name: str
    """Tree-path name, e.g. ``sac.actor_params.params.Dense_0.kernel``."""
    shape: tuple
    dtype: str
    stats: tuple[float, float, float, float] | None = None
    """Mean, std, min and max of a loaded non-empty floating array (else None)."""


@dataclasses.dataclass(frozen=True)
class CheckpointListing:
    """What ``checkpoint show`` prints: one checkpoint's selected leaves."""

    epoch: int
    epochs: list[int]
    """Every epoch with a checkpoint on disk."""
    arrays: list[StoredArray]
    mib: float
    """Size of the selected arrays [MiB]."""


def checkpoint_listing(run_dir: pathlib.Path, epoch: int | None = None, prefix: str = "",
                       values: bool = False) -> CheckpointListing:
    """The leaves of a checkpoint (default: the latest) whose name starts with ``prefix``, by
    name, shape and dtype, with their statistics when ``values`` (then the arrays are loaded),
    read without the run's config or trainer; raises :class:`RunError` when no leaf matches."""
    epoch, shapes = checkpoint_metadata(run_dir, epoch)
    shapes = {n: v for n, v in shapes.items() if n.startswith(prefix)}
    if not shapes:
        raise RunError(f"no stored array of {run_dir} epoch {epoch} is named {prefix}...")
    loaded = load_checkpoint_arrays(run_dir, epoch, prefix)[1] if values else {}
    arrays = []
    for n, (shape, dtype) in shapes.items():
        x = loaded.get(n)
        stats = None
        if x is not None and x.size and np.issubdtype(x.dtype, np.floating):
            stats = (float(x.mean()), float(x.std()), float(x.min()), float(x.max()))
        arrays.append(StoredArray(n, shape, dtype, stats))
    mib = sum(int(np.prod(s)) * np.dtype(d).itemsize for s, d in shapes.values()) / 2**20
    return CheckpointListing(epoch, checkpoint_epochs(run_dir), arrays, mib)


@contextlib.contextmanager
def _quiet_absl():
    import logging

    log = logging.getLogger("absl")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def checkpoint_meta(run_dir: pathlib.Path, epoch: int | None = None) -> tuple[int, dict]:
    """The JSON meta of a checkpoint (epoch, wall-clock, history, config, policy shapes), read
    without the run's config or trainer."""
    epoch = _pick_epoch(run_dir, epoch)
    f = pathlib.Path(run_dir) / "checkpoints" / str(epoch) / "meta" / "metadata"
    try:
        return epoch, json.loads(f.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise RunError(f"{f}: cannot read the checkpoint's meta ({e})") from None


def load_policies(run_dir: pathlib.Path, epoch: int | None = None) -> tuple[int, Policy, dict]:
    """The seeds' policies of an evaluated epoch's snapshot or a checkpoint's ``policy`` item
    (leading seed axis, numpy leaves) and their meta (``lead``, ``env_steps`` per seed)."""
    if epoch is not None and epoch in snapshot_epochs(run_dir):
        from flax import serialization

        base = pathlib.Path(run_dir) / "policies" / f"epoch_{int(epoch):05d}"
        meta = json.loads(base.with_suffix(".json").read_text())
        blob = base.with_suffix(".msgpack").read_bytes()
        if hashlib.sha256(blob).hexdigest() != meta["sha256"]:
            raise RunError(f"{base}.msgpack does not match its SHA-256 (corrupt or replaced file)")
        tree = serialization.msgpack_restore(blob)
        return epoch, Policy.from_arrays(jax.tree.map(np.asarray, tree), meta), meta
    epoch, meta = checkpoint_meta(run_dir, epoch)
    if "policy" not in meta:
        raise RunError(f"{run_dir} epoch {epoch} has no policy item (written by an older version)")
    _, arrays = load_checkpoint_arrays(run_dir, epoch, item="policy")
    return epoch, Policy.from_arrays(_nest(list(arrays), list(arrays.values())), meta["policy"]), meta["policy"]


def _pick_epoch(run_dir: pathlib.Path, epoch: int | None) -> int:
    on_disk = checkpoint_epochs(run_dir)
    if not on_disk:
        raise RunError(f"{run_dir} has no checkpoint")
    if epoch is None:
        return on_disk[-1]
    if epoch not in on_disk:
        raise RunError(f"{run_dir} has no checkpoint of epoch {epoch} (on disk: {on_disk})")
    return epoch
