"""Training and evaluation on episode files, split by object: what the Prefect tasks call."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from adaptigraph.dynamics.compare import compare
from adaptigraph.dynamics.config import VARIANTS, MaterialInfo, ModelConfig, ModelInputError, TrainConfig
from adaptigraph.dynamics.learned import LearnedSimulator
from adaptigraph.dynamics.train import TrainResult, train
from adaptigraph.dynamics.windows import StepPush, load_steps, split_episodes
from adaptigraph.episodes import EpisodeReader
from registry import get_material


def dataset_material(path: str) -> str:
    with EpisodeReader(path) as reader:
        return reader.material


def splits(path: str, config: TrainConfig) -> dict[str, list[str]]:
    with EpisodeReader(path) as reader:
        names = reader.names
    return split_episodes(names, config.validation_fraction, config.test_fraction, config.split_seed)


def load_split(paths: list[str], config: TrainConfig, part: str, travel: dict[str, float]) -> list[StepPush]:
    out = []
    for path in paths:
        material = dataset_material(path)
        out += load_steps(path, travel[material], set(splits(path, config)[part]))
    return out


def model_config(paths: list[str], variant: str, overrides: dict | None = None) -> ModelConfig:
    """The config of `variant` for the materials of these data sets (declarations from the registry)."""
    if variant not in VARIANTS:
        raise ModelInputError(f"unknown model variant {variant!r} (known: {', '.join(VARIANTS)})")
    materials = tuple(MaterialInfo.from_registry(get_material(m)) for m in sorted({dataset_material(p) for p in paths}))
    return ModelConfig(materials=materials, **VARIANTS[variant], **(overrides or {}))


def fit(paths: list[str], variant: str, config: TrainConfig, overrides: dict | None = None,
        checkpoint: str | None = None, on_epoch: Callable[[dict], None] | None = None,
        progress: bool = True, label: str = "", init: LearnedSimulator | None = None) -> TrainResult:
    """Train `variant` on the train split of every data set; validation on their validation splits.

    `init`: a model to warm-start from (see `train`)."""
    cfg = model_config(paths, variant, overrides)
    travel = {m.name: m.tool_travel for m in cfg.materials}
    return train(cfg, config, load_split(paths, config, "train", travel), load_split(paths, config, "validation", travel),
                 checkpoint=checkpoint, on_epoch=on_epoch, progress=progress, label=label or variant, init=init)


def check_dataset(model: LearnedSimulator, path: str) -> None:
    material = dataset_material(path)
    model.config.material(material)  # raises, naming what the model knows


def evaluate(ours: LearnedSimulator, baselines: dict[str, LearnedSimulator], paths: list[str],
             config: TrainConfig) -> dict:
    """The comparison on the held-out objects (test split) of every data set."""
    for path in paths:
        check_dataset(ours, path)
    travel = {m.name: m.tool_travel for m in ours.config.materials}
    test = load_split(paths, config, "test", travel)
    if not test:
        raise ModelInputError("the test split is empty: the data set has too few episodes")
    return compare(ours, baselines, test)


def train_config_from(data: dict) -> TrainConfig:
    """A TrainConfig from its dict (JSON turns tuples into lists)."""
    values = {f.name: data[f.name] for f in dataclasses.fields(TrainConfig) if f.name in data}
    if "curriculum" in values:
        values["curriculum"] = tuple(values["curriculum"])
    return TrainConfig(**values)
