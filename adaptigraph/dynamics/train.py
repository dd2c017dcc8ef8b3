"""Training: K-step autoregressive loss with backpropagation through time, Adam, resumable checkpoints."""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from adaptigraph.dynamics.config import ModelConfig, ModelInputError, Normalization, TrainConfig
from adaptigraph.dynamics.device import pick_device
from adaptigraph.dynamics.learned import LearnedSimulator, normalize_phi
from adaptigraph.dynamics.network import initialize
from adaptigraph.dynamics.windows import StepPush, Windows
from adaptigraph.files import atomic_path
from adaptigraph.metrics import chamfer

STAT_WINDOWS = 512  # windows sampled to estimate the normalization statistics


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite; the last good checkpoint is kept."""


@dataclass
class TrainResult:
    model: LearnedSimulator
    history: list[dict] = field(default_factory=list)  # per epoch: epoch, rollout_prefix, train_loss,
    # validation_loss, validation_rollout (m), seconds
    resumed_from: int = 0
    best_epoch: int = 0  # the epoch whose weights `model` holds: lowest validation rollout error


def with_phi_means(config: ModelConfig, pushes: list[StepPush]) -> ModelConfig:
    """Record each material's mean normalized φ over the training objects (known properties only)."""
    materials = []
    for info in config.materials:
        seen = {p.episode: normalize_phi(info.scales, [p.properties[k] for k in info.properties])
                for p in pushes if p.material == info.name and p.properties
                and set(info.properties) <= set(p.properties)}
        mean = tuple(float(v) for v in np.mean(list(seen.values()), axis=0)) if seen else ()
        materials.append(replace(info, phi_mean=mean))
    return replace(config, materials=tuple(materials))


def normalization_from(pushes: list[StepPush], model: LearnedSimulator, seed: int) -> Normalization:
    """Isotropic scales: object and tool displacement per step, relative positions along edges."""
    windows = Windows(pushes, model, ahead=1)
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(windows), size=min(STAT_WINDOWS, len(windows)), replace=False)
    state, tools_next, targets = windows.batch(chosen)
    receivers, senders, _ = model.edges(state)
    pos = torch.cat([state.objects[-1], state.tools[-1]])
    std = lambda x: float(x.pow(2).mean().sqrt()) if x.numel() else 1.0  # noqa: E731 - RMS about zero
    return Normalization(position=std(pos[receivers] - pos[senders]) or 1.0,
                         velocity=std(targets[0] - state.objects[-1]) or 1.0,
                         tool=std(tools_next[0] - state.tools[-1]) or 1.0)


ARCHITECTURE = ("history", "hidden", "propagation_steps", "mlp_layers", "layer_norm", "global_context", "rigid_motion",
                "rigid_fit", "deformation_gate", "tool_lookahead")  # what a warm start must share with its base model
GRAPH = ("object_radius", "object_neighbours", "tool_radius", "tool_neighbours", "tool_travel")  # ... per material
FIRST_NODE_LAYER = "network.node_encoder.0.weight"


def warm_start(model: LearnedSimulator, base: LearnedSimulator) -> None:
    """Start `model` from `base`'s weights: the same network, except node inputs added or dropped.

    Node input columns are matched by name (materials, property slots, velocities); a new input (a
    property just promoted from an effect, say) starts with zero weight, so before training the model
    predicts exactly what the base model predicts, whatever the new property's value.

    Raises:
        ModelInputError: the two models differ in architecture or in a shared material's graph (naming
            the setting), or share no material.
    """
    for name in ARCHITECTURE + ("use_material", "use_properties"):
        mine, theirs = getattr(model.config, name), getattr(base.config, name)
        if mine != theirs:
            raise ModelInputError(f"cannot warm-start: the base model has {name}={theirs!r}, this model {mine!r}")
    mine, theirs = {m.name for m in model.config.materials}, {m.name for m in base.config.materials}
    if not mine & theirs:
        raise ModelInputError(f"cannot warm-start: the base model knows {', '.join(sorted(theirs))}, "
                              f"not {', '.join(sorted(mine))}")
    for name in sorted(mine & theirs):
        a, b = model.config.material(name), base.config.material(name)
        for field_ in GRAPH:
            if getattr(a, field_) != getattr(b, field_):
                raise ModelInputError(f"cannot warm-start: the base model's {name} graph has {field_}="
                                      f"{getattr(b, field_)!r}, this model's {getattr(a, field_)!r}")
    source = base.state_dict()
    target = model.state_dict()
    columns = {n: i for i, n in enumerate(base.node_feature_names())}
    with torch.no_grad():
        for key, value in target.items():
            if key == FIRST_NODE_LAYER:
                value.zero_()
                for j, n in enumerate(model.node_feature_names()):
                    if n in columns:
                        value[:, j] = source[key][:, columns[n]]
            else:
                value.copy_(source[key])


def k_step_loss(model: LearnedSimulator, windows: Windows, chosen, noise: float = 0.0,
                generator: torch.Generator | None = None, rigid_noise: float = 0.0,
                noise_low: float = 0.0) -> torch.Tensor:
    """Mean over the loss steps of the chosen windows of the squared position error of every object
    particle, in units of the displacement scale. Each window's prefix steps are rolled out first (as
    far as every window of the batch has one, without gradient) and carry no loss; nor do padded steps
    past a push's end."""
    state, futures, targets = windows.batch(chosen, noise, generator, rigid_noise=rigid_noise, noise_low=noise_low)
    # the contact rule (`LearnedSimulator.kept_out`) holds the model's rollouts, not its training, so training is
    # what it was. Trained through, it gained nothing (quick, tuning data seed 0, training seed 0, 40 held-out
    # ropes, the rule at rollout only -> trained through: true φ 19.14 -> 19.06 mm, mean φ 22.76 -> 22.89 mm,
    # Spearman from 3 pushes 0.923 -> 0.909, held-out error after adaptation 18.5 -> 18.9 mm)
    state = replace(state, contact=None)
    device = model.device
    state, futures, targets = state.to(device), futures.to(device), targets.to(device)
    scale = model.config.normalization.velocity
    counts = torch.tensor(state.object_counts, device=device)
    per_node = torch.repeat_interleave(torch.tensor(windows.lengths(chosen), device=device), counts)  # [No] steps
    free = torch.repeat_interleave(torch.tensor(windows.prefixes(chosen), device=device), counts)  # [No] no loss
    shared = int(free.min())
    with torch.no_grad():
        for k in range(shared):
            state = state.advanced(model.step(state, futures[k]), futures[k])
    total = 0.0
    for k in range(shared, len(futures)):
        nxt = model.step(state, futures[k])
        err = ((nxt - targets[k]) / scale).pow(2).sum(dim=-1)
        total = total + (err * ((per_node > k) & (free <= k))).sum()
        state = state.advanced(nxt, futures[k])
    return total / (per_node - free).sum()


def evaluate_loss(model: LearnedSimulator, windows: Windows, batch_size: int) -> float:
    with torch.no_grad():
        losses = [float(k_step_loss(model, windows, range(i, min(i + batch_size, len(windows)))))
                  * (min(i + batch_size, len(windows)) - i) for i in range(0, len(windows), batch_size)]
    return sum(losses) / len(windows)


def rollout_error(model: LearnedSimulator, pushes: list[StepPush]) -> float:
    """Mean over pushes of the Chamfer distance (m) between the state a whole-push rollout from the
    push's first state ends in and the recorded one, each push given its object's true φ (the
    training-mean φ where the file has none): the held-out evaluation's headline metric."""
    from adaptigraph.dynamics.evaluate import rollout_pushes, unit_phi

    def phi(p: StepPush) -> np.ndarray:
        info = model.config.material(p.material)
        if p.properties and set(info.properties) <= set(p.properties):
            return unit_phi(model, p)
        return np.asarray(info.mean_phi())

    with torch.no_grad():
        rolled = rollout_pushes(model, pushes, [phi(p) for p in pushes])
        ends = [chamfer(torch.from_numpy(r[-1]), torch.from_numpy(p.steps.object[-1].astype(np.float64)))
                for r, p in zip(rolled, pushes)]
    return float(torch.stack(ends).mean())


def rollout_prefix(config: TrainConfig, epoch: int) -> int:
    """Steps each window is rolled out without gradient at `epoch` (from 0): none until the first
    `curriculum` fraction of the epochs, then growing linearly to `rollout_prefix` at the second."""
    start, end = config.curriculum
    progress = epoch / max(1, config.epochs - 1)
    grown = float(np.clip((progress - start) / max(end - start, 1e-9), 0.0, 1.0))
    return int(round(config.rollout_prefix * grown))


def windows_per_batch(config: TrainConfig, prefix: int) -> int:
    """Windows in a batch whose windows start with `prefix` steps without gradient: each costs about a
    third of a training step, so a batch costs about what `batch_size` windows without a prefix do."""
    return max(2, int(round(config.batch_size * config.steps_ahead / (config.steps_ahead + prefix / 3))))


def _save(path: Path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def train(model_config: ModelConfig, config: TrainConfig, train_pushes: list[StepPush],
          validation_pushes: list[StepPush], checkpoint: str | Path | None = None,
          on_epoch: Callable[[dict], None] | None = None, progress: bool = True, label: str = "",
          init: LearnedSimulator | None = None) -> TrainResult:
    """Train a model; with `checkpoint`, resume from it if present and update it after every epoch.

    With `init`, start from that model's weights and input scales (`warm_start`) instead of a random
    draw: a model retrained after an effect was added learns the new input and keeps the rest. Its
    network is the base model's (the `ARCHITECTURE` settings are taken from it), so a base model
    trained before a default changed still warm-starts.

    Raises:
        TrainingDiverged: a NaN/inf loss, naming the epoch and batch (the checkpoint keeps the last good epoch).
    """
    torch.set_num_threads(config.threads)
    device = pick_device(config.device)
    if init is not None:
        model_config = replace(model_config, **{name: getattr(init.config, name) for name in ARCHITECTURE})
    model_config = with_phi_means(model_config, train_pushes)
    model = LearnedSimulator(model_config)
    norm = init.config.normalization if init is not None else normalization_from(train_pushes, model, config.seed)
    model = LearnedSimulator(replace(model_config, normalization=norm))
    initialize(model, config.seed)
    if init is not None:
        warm_start(model, init)
    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    val_w = Windows(validation_pushes, model, config.steps_ahead) if validation_pushes else None
    per_epoch = math.ceil(len(Windows(train_pushes, model, config.steps_ahead)) / config.batch_size)
    gamma = config.lr_decay ** (1.0 / max(1, config.epochs * per_epoch))
    result, start_epoch = TrainResult(model), 0
    best: dict = {"score": math.inf, "epoch": 0, "model": None}
    checkpoint = Path(checkpoint) if checkpoint else None
    if checkpoint and checkpoint.exists():
        saved = torch.load(checkpoint, weights_only=True, map_location=device)
        model.load_state_dict(saved["model"]), optimizer.load_state_dict(saved["optimizer"])
        start_epoch, result.history, result.resumed_from = saved["epoch"], saved["history"], saved["epoch"]
        best = saved.get("best", best)  # a checkpoint without it: the resumed run's epochs compete
    for epoch in range(start_epoch, config.epochs):
        started = time.perf_counter()
        prefix = rollout_prefix(config, epoch)
        train_w = Windows(train_pushes, model, config.steps_ahead, truncate=True, prefix=prefix)
        size = windows_per_batch(config, prefix)
        order = np.resize(np.random.default_rng([config.seed, epoch]).permutation(len(train_w)), per_epoch * size)
        noise_gen = torch.Generator().manual_seed(config.seed * 100003 + epoch)
        total = 0.0
        model.train()
        for b in range(per_epoch):
            for group in optimizer.param_groups:
                group["lr"] = config.learning_rate * gamma ** (epoch * per_epoch + b)
            loss = k_step_loss(model, train_w, order[b * size:(b + 1) * size], config.noise, noise_gen,
                               config.rigid_noise, config.noise_low)
            if not torch.isfinite(loss):
                raise TrainingDiverged(f"loss is {float(loss)} at epoch {epoch + 1}, batch {b + 1}; "
                                       f"the checkpoint keeps epoch {epoch}")
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item()
        model.eval()
        row = {"epoch": epoch + 1, "rollout_prefix": prefix, "train_loss": total / per_epoch,
               "validation_loss": evaluate_loss(model, val_w, 4 * config.batch_size) if val_w else float("nan"),
               "validation_rollout": rollout_error(model, validation_pushes) if validation_pushes else float("nan")}
        row["seconds"] = time.perf_counter() - started
        result.history.append(row)
        score = row["validation_rollout"] if validation_pushes else -row["epoch"]  # no validation: the last epoch
        if score < best["score"]:
            best = {"score": score, "epoch": row["epoch"], "model": copy.deepcopy(model.state_dict())}
        if progress:
            print(f"{label}{' ' if label else ''}epoch {row['epoch']}/{config.epochs} (prefix {prefix}): train "
                  f"{row['train_loss']:.4f}, validation {row['validation_loss']:.4f}, validation rollout "
                  f"{row['validation_rollout'] * 1e3:.2f} mm ({row['seconds']:.1f} s)", file=sys.stderr)
        if checkpoint:
            _save(checkpoint, {"model": model.state_dict(), "optimizer": optimizer.state_dict(),
                               "epoch": epoch + 1, "history": result.history, "config": model.config.to_dict(),
                               "best": best})
        if on_epoch:
            on_epoch(row)
    if best["model"] is not None:
        model.load_state_dict(best["model"])
    result.best_epoch = best["epoch"]
    model.to("cpu")  # what is saved and used after training lives on the CPU
    return result
