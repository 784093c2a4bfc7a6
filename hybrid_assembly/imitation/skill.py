"""Skill policies: HGCIL and its baselines GCBC-relabeling and BC (paper Sec. IV-A).

One network and one training loop for three methods, differing only in the dataset
(:mod:`hybrid_assembly.imitation.relabel`):

=========  ======================  ==================  ==================================
method     input                   target              data
=========  ======================  ==================  ==================================
hgcil      (p, p_h)                sub-goal p_l        Algorithm 1 triplets (W_s, W_m)
gcbc       (p, p_goal)             next pose p^{t+1}   flat relabeling, window W_s
bc         p                       next pose p^{t+1}   (p^t, p^{t+1}) pairs
=========  ======================  ==================  ==================================

Network (paper): 3 hidden layers of 256, ReLU, dropout 0.1, input normalisation with the
training set's statistics, unnormalised regression output (the target pose directly); Adam
with batch 256 and a learning rate decaying from 1e-3. Demonstrations are resampled to the
policy rate (20 Hz) first, so "next pose" is 50 ms ahead and the windows are in policy steps.

Training is one jitted ``lax.scan`` per evaluation chunk; the validation loss on the
held-out demonstrations picks the best parameters. The loss is the squared error of each
pose coordinate divided by the spread (std) of its targets, so millimetres of position count
as much as hundredths of a radian.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization, struct

from hybrid_assembly.imitation import demos_io, relabel

METHODS = relabel.METHODS


@dataclasses.dataclass(frozen=True)
class SkillConfig:
    """Skill-policy network and training settings."""

    method: str = "hgcil"
    """hgcil, gcbc or bc."""
    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths."""
    dropout: float = 0.1
    """Dropout rate (training only)."""
    dropout_all_layers: bool = False
    """Dropout after every hidden layer (else after the last one only; see :class:`SkillMLP`)."""
    batch_size: int = 256
    """Samples per gradient step."""
    learning_rate: float = 1e-3
    """Initial Adam learning rate."""
    final_learning_rate: float = 1e-5
    """Learning rate at the last step (exponential decay)."""
    steps: int = 20_000
    """Gradient steps."""
    eval_every: int = 1_000
    """Steps between validation evaluations (one jitted scan each)."""
    ws_frac: float = 0.85
    """W_s as a fraction of each trajectory's length."""
    wm_frac: float = 0.30
    """W_m as a fraction of each trajectory's length."""
    policy_dt: float = 0.05
    """Demonstrations are resampled to this step [s] (the 20 Hz policy rate)."""
    std_floor: float = 1e-3
    """Smallest input std used by the normaliser [m or rad]."""
    val_samples: int = 8192
    """Fixed validation samples drawn from the held-out demonstrations."""
    seed: int = 0
    """Initialisation, dropout and sampling seed."""
    drop_dwells: bool = False
    """For the next-pose methods (gcbc, bc): drop the samples where a demonstration dwells
    (:func:`drop_dwells`) before relabeling. A dwelling sample's next pose is the pose itself,
    a fixed point that a policy imitating next poses can stall on; HGCIL's sub-goals lie W_m
    ahead and keep every sample. Off by default: on the shipped demos it lets BC seat 90 % of
    Result 3's trials (collisions off) but GCBC none (docs/results.md, Result 3)."""
    dwell_tol: tuple[float, float] = (5e-5, 5e-4)
    """A sample dwells while it is within this distance (position [m], rotation [rad]) of the
    last kept one: half the demonstrations' mean step at 20 Hz."""

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.steps < 1 or self.eval_every < 1 or self.batch_size < 1:
            raise ValueError("steps, eval_every and batch_size must be >= 1")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    @property
    def input_size(self) -> int:
        return 6 if self.method == "bc" else 12


class SkillMLP(nn.Module):
    """Normalised input -> hidden ReLU layers with dropout -> 6-D pose.

    ``dropout_all_layers=False`` drops out only the last hidden layer's activations, which the
    linear head averages exactly: at test time (no dropout) the network then predicts the mean it
    was trained for. Dropout before an earlier ReLU biases that mean; measured on the shipped
    demonstrations, the HGCIL fixed point at the seat moved 0.6 mm (the leg into the ridge, the
    chain's end near the edge of the 1 mm success tolerance)."""

    hidden: Sequence[int]
    dropout: float
    dropout_all_layers: bool = False

    @nn.compact
    def __call__(self, x, *, train: bool = False):
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width)(x))
            if self.dropout_all_layers or i == len(self.hidden) - 1:
                x = nn.Dropout(self.dropout, deterministic=not train)(x)
        return nn.Dense(6)(x)


@struct.dataclass
class Normalizer:
    """Input statistics of the training set."""

    mean: jnp.ndarray
    std: jnp.ndarray

    def __call__(self, x):
        return (x - self.mean) / self.std


@struct.dataclass
class SkillPolicy:
    """Everything needed to run a trained skill policy."""

    params: dict
    norm: Normalizer
    """Input statistics."""
    out: Normalizer
    """Target statistics: the network's last layer is read in these units (see :func:`train`)."""
    config: SkillConfig = struct.field(pytree_node=False)

    def apply(self, x: jnp.ndarray) -> jnp.ndarray:
        """The predicted pose for inputs ``x`` ([..., input_size])."""
        net = SkillMLP(self.config.hidden, self.config.dropout, self.config.dropout_all_layers)
        return self.out.mean + self.out.std * net.apply({"params": self.params}, self.norm(x))

    def __call__(self, p: jnp.ndarray, p_h: jnp.ndarray) -> jnp.ndarray:
        """Target pose for current pose ``p`` and goal ``p_h`` (sub-goal or next pose)."""
        x = p if self.config.method == "bc" else jnp.concatenate([p, p_h], axis=-1)
        return self.apply(x)


@struct.dataclass
class TrainState:
    params: dict
    opt_state: optax.OptState
    key: jnp.ndarray
    step: jnp.ndarray


def drop_dwells(pose: np.ndarray, tol_pos: float, tol_rot: float) -> np.ndarray:
    """The samples of a ``[T, 6]`` pose trajectory that move: each kept sample is more than
    ``tol_pos`` (position) or ``tol_rot`` (rotation) from the last kept one; the first and the
    last sample are always kept."""
    pose = np.asarray(pose)
    keep, last = [0], pose[0]
    for i in range(1, len(pose) - 1):
        if (np.linalg.norm(pose[i, :3] - last[:3]) > tol_pos) or (np.linalg.norm(pose[i, 3:] - last[3:]) > tol_rot):
            keep.append(i)
            last = pose[i]
    keep.append(len(pose) - 1)
    return pose[np.asarray(keep)]


def prepare(demos: Sequence[demos_io.Demo], dt: float, cfg: SkillConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Resample demos to ``dt`` and pad them into ``(poses [N, T_max+1, 6], lengths [N])``;
    with ``cfg`` of a next-pose method, its dwells are dropped first (:attr:`SkillConfig.drop_dwells`)."""
    if not demos:
        raise ValueError("no demonstrations given")
    trajs = [demos_io.resample(d, dt).pose for d in demos]
    if cfg is not None and cfg.drop_dwells and cfg.method != "hgcil":
        trajs = [drop_dwells(t, *cfg.dwell_tol) for t in trajs]
    return relabel.pad_trajectories(trajs)


def split_demos(demos: Sequence[demos_io.Demo]) -> tuple[list, list]:
    """Train and validation demos by their ``split`` metadata (all train if none is marked)."""
    val = [d for d in demos if d.meta.get("split") == "validation"]
    train = [d for d in demos if d.meta.get("split") != "validation"]
    return train, val


def train(cfg: SkillConfig, train_demos, val_demos, log: Callable[[str], None] = print) -> tuple[SkillPolicy, dict]:
    """Train a skill policy; returns the best (lowest validation loss) policy and the history."""
    poses, lengths = prepare(train_demos, cfg.policy_dt, cfg)
    sample = relabel.make_method_sampler(cfg.method, lengths, cfg.ws_frac, cfg.wm_frac)
    poses = jnp.asarray(poses)
    key = jax.random.PRNGKey(cfg.seed)
    k_norm, k_val, k_init, k_train = jax.random.split(key, 4)
    x_big, y_big = sample(k_norm, poses, 65536)
    # The std is floored: coordinates that barely vary in the demos (y, phi, psi) would
    # otherwise turn the tiny deviations of execution into huge normalised inputs.
    norm = Normalizer(mean=jnp.mean(x_big, 0), std=jnp.maximum(jnp.std(x_big, 0), cfg.std_floor))
    # The policy outputs a pose (a plain regression, no squashing), read off the last layer in
    # units of the targets' spread: the loss is then the squared error of each coordinate over
    # its spread. A plain sum of squares in metres and radians lets the angles (errors of
    # 1e-2 rad) drown the positions (errors of 1e-3 m), and the fit ends millimetres from the
    # seat, outside the success tolerance.
    out = Normalizer(mean=jnp.mean(y_big, 0), std=jnp.maximum(jnp.std(y_big, 0), cfg.std_floor))
    if val_demos:
        vposes, vlengths = prepare(val_demos, cfg.policy_dt, cfg)
        vx, vy = relabel.make_method_sampler(cfg.method, vlengths, cfg.ws_frac, cfg.wm_frac)(
            k_val, jnp.asarray(vposes), cfg.val_samples)
    else:
        vx, vy = sample(k_val, poses, cfg.val_samples)
        log("  no validation demos: validating on held-out samples of the training demos")
    net = SkillMLP(cfg.hidden, cfg.dropout, cfg.dropout_all_layers)
    params = net.init(k_init, jnp.zeros((1, cfg.input_size)))["params"]
    schedule = optax.exponential_decay(cfg.learning_rate, transition_steps=cfg.steps,
                                       decay_rate=cfg.final_learning_rate / cfg.learning_rate)
    tx = optax.adam(schedule)
    state = TrainState(params=params, opt_state=tx.init(params), key=k_train, step=jnp.zeros((), jnp.int32))

    def loss_fn(params, x, y, dkey, train_mode):
        pred = net.apply({"params": params}, norm(x), train=train_mode, rngs={"dropout": dkey})
        return jnp.mean(jnp.sum((pred - out(y)) ** 2, axis=-1))

    def sgd_step(state: TrainState, _):
        key, ks, kd = jax.random.split(state.key, 3)
        x, y = sample(ks, poses, cfg.batch_size)
        loss, grads = jax.value_and_grad(loss_fn)(state.params, x, y, kd, True)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        return TrainState(params=params, opt_state=opt_state, key=key, step=state.step + 1), loss

    @jax.jit
    def chunk(state):
        state, losses = jax.lax.scan(sgd_step, state, None, length=cfg.eval_every)
        val = loss_fn(state.params, vx, vy, jax.random.PRNGKey(0), False)
        return state, losses.mean(), val

    history = {"step": [], "train_loss": [], "val_loss": [], "wall_s": []}
    best_val, best_params = np.inf, state.params
    t0 = time.perf_counter()
    n_chunks = -(-cfg.steps // cfg.eval_every)
    for c in range(n_chunks):
        state, tl, vl = chunk(state)
        tl, vl = float(tl), float(vl)
        step = (c + 1) * cfg.eval_every
        history["step"].append(step); history["train_loss"].append(tl); history["val_loss"].append(vl)
        history["wall_s"].append(time.perf_counter() - t0)
        mark = ""
        if vl < best_val:
            best_val, best_params, mark = vl, state.params, " *"
        log(f"  [{cfg.method}] step {step:>7}/{n_chunks * cfg.eval_every}  train {tl:.3e}  val {vl:.3e}  "
            f"({history['wall_s'][-1]:.0f} s){mark}")
    history["best_val_loss"] = best_val
    history["dataset_size"] = relabel.method_dataset_size(cfg.method, lengths, cfg.ws_frac)
    return SkillPolicy(params=best_params, norm=norm, out=out, config=cfg), history


def save(policy: SkillPolicy, out: pathlib.Path, history: dict | None = None) -> pathlib.Path:
    """Write ``skill.msgpack`` (params + normaliser) and ``config.json`` to ``out``."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    blob = serialization.to_bytes(to_tree(policy))
    (out / "skill.msgpack").write_bytes(blob)
    meta = {"format": "hybrid-assembly-skill", "version": FORMAT_VERSION, "config": dataclasses.asdict(policy.config)}
    if history is not None:
        meta["history"] = history
    (out / "config.json").write_text(json.dumps(meta, indent=1))
    return out


def load(path: pathlib.Path) -> SkillPolicy:
    """Load a policy written by :func:`save` (a folder with skill.msgpack and config.json)."""
    path = pathlib.Path(path)
    cfg_file, blob_file = path / "config.json", path / "skill.msgpack"
    for f in (cfg_file, blob_file):
        if not f.exists():
            raise FileNotFoundError(f"{f} not found: is {path} a skill policy folder (hybrid-assembly skill train)?")
    meta = json.loads(cfg_file.read_text())
    if meta.get("format") != "hybrid-assembly-skill":
        raise ValueError(f"{cfg_file} is not a hybrid-assembly skill policy")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(f"{cfg_file}: skill format version {meta.get('version')}, this release reads "
                         f"{FORMAT_VERSION}; retrain it with `hybrid-assembly skill train`")
    c = meta["config"]
    known = {f.name for f in dataclasses.fields(SkillConfig)}
    unknown = sorted(set(c) - known)
    if unknown:
        raise ValueError(f"{cfg_file}: unknown skill config fields {unknown}")
    c["hidden"] = tuple(c["hidden"])
    cfg = SkillConfig(**c)
    return from_tree(serialization.from_bytes(tree_template(cfg), blob_file.read_bytes()), cfg)


FORMAT_VERSION = 2
"""Version of the saved skill format (2: the target statistics ``out_mean``/``out_std``)."""


def to_tree(policy: SkillPolicy) -> dict:
    """The policy's arrays as a plain dict (what ``skill.msgpack`` and bundles store)."""
    return {"params": jax.device_get(policy.params), "mean": np.asarray(policy.norm.mean),
            "std": np.asarray(policy.norm.std), "out_mean": np.asarray(policy.out.mean),
            "out_std": np.asarray(policy.out.std)}


def tree_template(cfg: SkillConfig) -> dict:
    """A dict shaped like :func:`to_tree`'s for ``cfg`` (to restore into)."""
    net = SkillMLP(cfg.hidden, cfg.dropout, cfg.dropout_all_layers)
    return {"params": net.init(jax.random.PRNGKey(0), jnp.zeros((1, cfg.input_size)))["params"],
            "mean": np.zeros(cfg.input_size, np.float32), "std": np.ones(cfg.input_size, np.float32),
            "out_mean": np.zeros(6, np.float32), "out_std": np.ones(6, np.float32)}


def from_tree(tree: dict, cfg: SkillConfig) -> SkillPolicy:
    """The policy from a :func:`to_tree` dict."""
    return SkillPolicy(params=tree["params"], norm=Normalizer(jnp.asarray(tree["mean"]), jnp.asarray(tree["std"])),
                       out=Normalizer(jnp.asarray(tree["out_mean"]), jnp.asarray(tree["out_std"])), config=cfg)


def plot_history(history: dict, path: pathlib.Path, method: str) -> None:
    """Training and validation loss against steps (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(history["step"], history["train_loss"], label="train (dropout on)")
    ax.semilogy(history["step"], history["val_loss"], label="validation")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("squared error / target spread^2")
    ax.set_title(f"{method} skill policy")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_eval(out: pathlib.Path, stats, policy_dt: float) -> None:
    """``eval.csv`` (one row per trial) and ``eval.png`` (x, z, theta of every trial against
    time, ``policy_dt`` seconds per step)."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(out / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "score", "reached", "steps", "path_length_m", "deviation_m", "start_x", "start_z",
                    "start_theta"])
        for b in range(len(stats.final_score)):
            w.writerow([b, f"{stats.final_score[b]:.4f}", int(stats.reached[b]), int(stats.steps[b]),
                        f"{stats.path_length[b]:.5f}", f"{stats.deviation[b]:.5f}", f"{stats.starts[b, 0]:.5f}",
                        f"{stats.starts[b, 2]:.5f}", f"{stats.starts[b, 4]:.5f}"])
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for b in range(len(stats.final_score)):
        end = int(stats.steps[b])
        poses = np.concatenate([stats.starts[b][None], stats.poses[b, :end]])
        t = np.arange(len(poses)) * policy_dt
        for j, (k, sc) in enumerate(((0, 1e3), (2, 1e3), (4, np.rad2deg(1)))):
            ax[j].plot(t, poses[:, k] * sc, lw=0.8, alpha=0.7)
    for a, lab in zip(ax, ("x [mm]", "z [mm]", "theta [deg]")):
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
    ax[2].set_xlabel("time [s]")
    fig.suptitle("skill policy trials")
    fig.tight_layout()
    fig.savefig(out / "eval.png", dpi=110)
    plt.close(fig)
