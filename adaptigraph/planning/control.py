"""Closed-loop planning (MPC): estimate φ from a few curiosity-chosen pushes, then plan each push with MPPI
through the model, execute it in the world (the project's simulator), observe and replan.

The same start and target are planned with three property vectors: the estimate (*adapted*), the
training mean (*without adaptation*) and the object's true φ (*true φ*, an upper reference). The paper's
simulator-based baseline (*simulator*, on request) fits φ by replaying the interactions in the material's
simulator and plans with the simulator itself as the model.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import torch

from adaptigraph.discovery.fit import simulator_parameters
from adaptigraph.dynamics.learned import LearnedSimulator, normalize_phi
from adaptigraph.dynamics.steps import contact_radius
from adaptigraph.episodes import Episode
from adaptigraph.estimation.adapt import adapt
from adaptigraph.estimation.baselines import adapt_in_simulator
from adaptigraph.estimation.curiosity import CuriosityConfig, choose_push, sample_actions
from adaptigraph.estimation.interactive import simulated_object
from adaptigraph.estimation.search import SearchConfig
from adaptigraph.planning.mppi import MPPIConfig
from adaptigraph.planning.push import predict_pushes, search_push, simulate_pushes
from adaptigraph.planning.tasks import PlanningInputError, final_error, penalties, sample_target, task_of, task_term
from registry import Material, Task

METHODS = ("adapted", "without_adaptation", "true_phi")  # what `plan` reports
BASELINES = ("simulator",)  # on request: simulator-based adaptation, the simulator planning

Predict = Callable[[np.ndarray, np.ndarray], torch.Tensor]  # (object [N, 3], pushes [C, 4]) -> [C, N', 3] m


@dataclass(frozen=True)
class PlanConfig:
    samples: int = 128  # pushes per MPPI iteration
    iterations: int = 3  # MPPI updates per planned push (after the best of `samples` random pushes)
    temperature: float = 0.05  # MPPI lambda on batch-normalized costs
    noise: float = 0.02  # m, std of the perturbations of a push's start and end
    steps: int = 10  # pushes at most per episode (the paper: 10)
    interactions: int = 3  # curiosity-chosen pushes that φ is estimated from before planning
    workers: int = 2  # simulator processes of the simulator baseline (its replays)
    search: SearchConfig = field(default_factory=SearchConfig)
    curiosity: CuriosityConfig = field(default_factory=CuriosityConfig)


def learned(model: LearnedSimulator, material: Material, unit_phi: np.ndarray) -> Predict:
    """The model's prediction of candidate pushes with the normalized property vector `unit_phi`."""
    contact = contact_radius(material.tool.kind, material.tool.radius)
    return lambda obj, actions: predict_pushes(model, material.name, obj, actions, unit_phi,
                                               tool_radius=material.tool.radius, contact=contact)


def push_costs(predict: Predict, material: Material, task: Task, obj: np.ndarray, target: np.ndarray,
               actions: np.ndarray) -> np.ndarray:
    """[C] task term of each push's predicted outcome plus the penalties (the paper's planning cost)."""
    states = predict(obj, actions)
    return task_term(task, states, target) + penalties(task, states, actions, obj, material.interaction.workspace)


def plan_push(predict: Predict, material: Material, task: Task, obj: np.ndarray, target: np.ndarray,
              config: PlanConfig, rng: np.random.Generator, warm: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """The next push [x0, y0, x1, y1] (m) and its predicted cost: the best of `samples` pushes aimed at the
    object (and `warm`, the last plan, when given) starts MPPI over the push's start and end."""
    cost = lambda actions: push_costs(predict, material, task, obj, target, actions)  # noqa: E731
    seeds = sample_actions(obj, config.samples, material.interaction.push_length, rng)
    if warm is not None:
        seeds = np.concatenate([seeds, np.asarray(warm, np.float64)[None]])
    return search_push(cost, seeds, material.interaction.workspace, material.interaction.push_length, config.noise,
                       MPPIConfig(samples=config.samples, iterations=config.iterations,
                                  temperature=config.temperature), rng)


@dataclass
class PlannedEpisode:
    seed: int
    truth: dict[str, float]  # the object's properties, registry units
    estimate: dict[str, float]  # from the interactions
    target: np.ndarray  # [N, 3] m
    start: np.ndarray  # [N, 3] m, after the interactions
    errors: dict[str, list[float]]  # per method: the task term after 0, 1, ... pushes (stops at success)
    actions: dict[str, list[list[float]]]  # per method: the executed pushes
    frames: dict[str, list[np.ndarray]]  # per method: the object after each push
    seconds: dict[str, float] = field(default_factory=dict)  # per method: its closed loop (planning and
    # simulation), and "estimation" / "simulator_estimation": each adaptation from the interactions


def plan_episode(model: LearnedSimulator, material: Material, task_name: str, seed: int,
                 config: PlanConfig, methods: tuple[str, ...] = METHODS) -> PlannedEpisode:
    """One object of `seed`: `interactions` curiosity pushes, φ estimated from them, a target drawn from the
    task's ranges; then each method's closed loop from that same state, at most `steps` pushes."""
    from sim.episode import record_push
    from sim.replay import Replays

    task = task_of(material, task_name)
    unknown = sorted(set(methods) - set(METHODS + BASELINES))
    if unknown:
        raise PlanningInputError(f"unknown planning method(s) {', '.join(unknown)} "
                                 f"(known: {', '.join(METHODS + BASELINES)})")
    if material.tool.particles != 1:
        raise PlanningInputError(f"material {material.name!r}: planning pushes a one-particle tool (a stick); "
                                 f"its tool has {material.tool.particles}")
    info = model.config.material(material.name)  # a model without the material: ModelInputError naming it
    scene, keep, truth, rng = simulated_object(material, seed)
    pushes, interaction_actions, belief = [], [], np.asarray(info.mean_phi())
    for _ in range(config.interactions):
        obj = scene.positions()[keep]
        action = choose_push(model, material.name, obj, belief, material.interaction.workspace,
                             material.interaction.push_length, config.curiosity, rng,
                             contact=contact_radius(material.tool.kind, material.tool.radius))
        interaction_actions.append(action)
        pushes.append(record_push(scene, action, material, keep))
    if task.cost == "mse" and not all(p.correspondence for p in pushes):
        raise PlanningInputError(f"task {task_name!r}: cost mse needs particles with correspondence")
    estimate = {k: float(v) for k, v in zip(info.properties, info.mean_phi())}
    unit_estimate, seconds = np.asarray(info.mean_phi()), {}
    episode = Episode(name=f"plan{seed}", tool=material.tool.kind, tool_radius=material.tool.radius,
                      pushes=tuple(pushes))
    if pushes:
        started = time.perf_counter()
        result = adapt(model, episode, material.name, None, config.search)
        estimate, unit_estimate = result.properties, result.estimate.phi
        seconds["estimation"] = time.perf_counter() - started
    start = scene.positions()[keep].astype(np.float64)
    target = sample_target(task, start, material.interaction.workspace, rng)
    phis = {"adapted": unit_estimate, "without_adaptation": np.asarray(info.mean_phi()),
            "true_phi": normalize_phi(info.scales, [truth[k] for k in info.properties])}
    with contextlib.ExitStack() as stack:
        predictors: dict[str, Predict] = {m: learned(model, material, phis[m]) for m in methods if m in phis}
        if "simulator" in methods:
            replays = stack.enter_context(Replays(material, workers=config.workers))
            params = simulator_parameters(material, np.full(len(material.properties), 0.5))  # the range's centre
            if pushes:
                started = time.perf_counter()
                fitted = adapt_in_simulator(material, episode, len(pushes), config.search, replays)
                params = material.physical_parameters(fitted.properties)
                seconds["simulator_estimation"] = time.perf_counter() - started
            predictors["simulator"] = partial(simulate_pushes, material, params, replays, keep=keep)
        errors, actions, frames = {}, {}, {}
        for i, method in enumerate(methods):
            started = time.perf_counter()
            world, _, _, _ = simulated_object(material, seed)  # the same object (the simulator is deterministic),
            for action in interaction_actions:  # brought to the same start by the same pushes
                record_push(world, action, material, keep)
            plan_rng = np.random.default_rng([seed, i])
            obj = world.positions()[keep].astype(np.float64)
            errors[method], actions[method], frames[method] = [final_error(task, obj, target)], [], [obj]
            warm = None
            for _ in range(config.steps):
                if errors[method][-1] <= task.threshold:
                    break
                warm, _ = plan_push(predictors[method], material, task, obj, target, config, plan_rng, warm)
                record_push(world, warm, material, keep)
                obj = world.positions()[keep].astype(np.float64)
                actions[method].append(warm.tolist())
                frames[method].append(obj)
                errors[method].append(final_error(task, obj, target))
            seconds[method] = time.perf_counter() - started
    return PlannedEpisode(seed, truth, estimate, target, start, errors, actions, frames, seconds)


def success_rates(episodes: list[PlannedEpisode], thresholds: np.ndarray) -> dict[str, np.ndarray]:
    """Per method: the share of episodes whose final error is at most each threshold."""
    out = {}
    for method in episodes[0].errors:
        final = np.array([e.errors[method][-1] for e in episodes])
        out[method] = (final[None, :] <= np.asarray(thresholds)[:, None]).mean(axis=1)
    return out


def errors_by_step(episodes: list[PlannedEpisode], steps: int) -> dict[str, np.ndarray]:
    """Per method: [episodes, steps + 1] the error after each push, a finished episode holding its last."""
    out = {}
    for method in episodes[0].errors:
        rows = []
        for e in episodes:
            err = e.errors[method]
            rows.append(err + [err[-1]] * (steps + 1 - len(err)))
        out[method] = np.array(rows)
    return out


def summarize(episodes: list[PlannedEpisode], task: Task, steps: int) -> dict:
    """Per method: success rate at the task's threshold, median final error, the error by step (25/50/75th
    percentiles over episodes); the JSON `adaptigraph plan` prints."""
    by_step = errors_by_step(episodes, steps)
    out = {}
    for method, rows in by_step.items():
        final = rows[:, -1]
        q = np.percentile(rows, [25, 50, 75], axis=0)
        out[method] = {"success_rate": float((final <= task.threshold).mean()),
                       "successes": int((final <= task.threshold).sum()),
                       "median_final_error": float(np.median(final)),
                       "errors_by_step": {"p25": q[0].tolist(), "median": q[1].tolist(), "p75": q[2].tolist()}}
    return out
