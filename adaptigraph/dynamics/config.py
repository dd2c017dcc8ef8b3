"""Typed configurations of the model and its training, each default with its reason."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from registry import Material, RegistryError, get_profile


class ModelInputError(ValueError):
    """Data or settings the model cannot use (another material, pushes too short, ...); one line."""


@dataclass(frozen=True)
class PropertyScale:
    """How one property is normalized to [0, 1] (frozen at training time, whatever the registry says later)."""

    low: float
    high: float
    log: bool


@dataclass(frozen=True)
class MaterialInfo:
    """What the model keeps of a material's declaration, so a saved model never depends on the registry."""

    name: str
    properties: tuple[str, ...]
    scales: tuple[PropertyScale, ...]
    object_radius: float
    object_neighbours: int
    tool_radius: float
    tool_neighbours: int
    tool_travel: float
    phi_mean: tuple[float, ...] = ()  # normalized mean φ of the training objects: the "w/o adaptation" input
    rigid: bool = False  # the object moves as one rigid body: its steps are rigid motions only
    planar: bool = True  # its motion is mostly in the table plane: the deformation gate applies (registry `planar`)
    point: tuple[int, int] | None = None  # properties (indices) naming a point in box coordinates (registry `point`)

    def mean_phi(self) -> tuple[float, ...]:
        return self.phi_mean or (0.5,) * len(self.properties)

    @classmethod
    def from_registry(cls, m: Material) -> MaterialInfo:
        scales = tuple(PropertyScale(q.range[0], q.range[1], q.sampling == "log_uniform") for q in m.properties.values())
        return cls(name=m.name, properties=tuple(m.properties), scales=scales,
                   object_radius=m.graph.object_radius, object_neighbours=m.graph.object_neighbours,
                   tool_radius=m.graph.tool_radius, tool_neighbours=m.graph.tool_neighbours,
                   tool_travel=m.steps.tool_travel, rigid=m.rigid, planar=m.planar,
                   point=None if m.point is None else tuple(list(m.properties).index(n) for n in m.point))


@dataclass(frozen=True)
class Normalization:
    """Scalar scales from training-data statistics (isotropic, so no direction is preferred)."""

    position: float = 0.02  # m, std of edge relative positions
    velocity: float = 0.005  # m per step, std of object displacement per step (also the target scale)
    tool: float = 0.01  # m per step, std of the tool's displacement per step


@dataclass(frozen=True)
class ModelConfig:
    materials: tuple[MaterialInfo, ...]
    use_material: bool = True  # the material one-hot on every node (the paper's M)
    use_properties: bool = True  # normalized φ on object nodes (the paper's φ)
    history: int = 3  # h: positions of the last h steps enter the features (paper: 3)
    hidden: int = 48  # latent width; 150 in the paper; 48 keeps 6 steps as cheap as 3 at 64 on 2 cores
    propagation_steps: int = 6  # L message-passing steps: a stiff rope moves as a whole, so its 25-30 cm should
    # lie within L hops of <= 5 cm (the paper's L = 3 gave the stiff quartile the worst rollouts)
    mlp_layers: int = 2  # hidden layers per MLP (GNS: 2)
    layer_norm: bool = True  # LayerNorm after encoder and processor MLPs: stabler long rollouts
    global_context: bool = True  # a per-graph mean of the latents fed back to every vertex at every step: one hop
    # to the whole object, which a stiff rope needs to move as one piece
    rigid_motion: bool = True  # each object's step is a planar rigid motion of the whole object (a translation
    # in the table plane and a turn about its centroid, from the graph's mean latent) plus a per-particle
    # deformation: a stiff rope moves almost rigidly (it also ranks estimated stiffness better, bench_estimate.py)
    rigid_fit: bool = True  # a rigid material's step is the planar rigid motion that best fits (least squares)
    # per-particle displacements, the graph head's motion included: each particle near the tool pushes, and the
    # turn follows from where it sits on the object (from its mean latent alone the box learned no turn at all)
    deformation_gate: bool = True  # (with rigid_motion and rigid_fit) a deformable object's step is the planar
    # rigid motion that best fits its particles' displacements plus g times the rest, g in (0, 1) decoded per
    # object from its mean latent: a stiff rope can move exactly rigidly (its per-particle bending, however
    # small per step, grew along a rollout: the stiffest ropes rolled out worse with their true φ than with the
    # mean) while a soft one keeps every deformation. Quick, data seed 0, 40 held-out ropes, training seeds 0 / 1:
    # rollouts with the true φ 28.2 -> 19.3 / 18.9 mm, the stiffest quartile 37.5 -> 15.4 / 18.2 mm (bench/README.md)
    tool_lookahead: bool = True  # tool edges also carry receiver − the tool's next position: contact is explicit
    tool_contact: bool = True  # rollouts keep a deformable object's particles out of a stick (`kept_out`), so a
    # push never passes through what it meets (not trained through: `train.k_step_loss`). Quick, tuning data seed
    # 0, training seed 0, 40 held-out ropes: rollouts with the true φ 19.27 -> 19.14 mm, the mean φ 22.83 -> 22.76,
    # the held-out error after adaptation from 3 pushes 18.7 -> 18.5 mm, its Spearman 0.923 either way; pushes
    # carried > 6 cm 31.0 mm either way: the rope lost over long carries is not lost through the stick
    normalization: Normalization = field(default_factory=Normalization)

    @property
    def property_slots(self) -> tuple[str, ...]:
        return tuple(f"{m.name}.{p}" for m in self.materials for p in m.properties)

    def material(self, name: str) -> MaterialInfo:
        for m in self.materials:
            if m.name == name:
                return m
        known = ", ".join(m.name for m in self.materials)
        raise ModelInputError(f"the model knows no material {name!r} (it was trained on: {known})")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        data = dict(data)
        materials = []
        for m in data.pop("materials"):
            m = dict(m)
            m["properties"] = tuple(m["properties"])
            m["scales"] = tuple(PropertyScale(**s) for s in m["scales"])
            m["phi_mean"] = tuple(m.get("phi_mean", ()))
            m["point"] = None if m.get("point") is None else tuple(m["point"])
            materials.append(MaterialInfo(**m))
        norm = Normalization(**data.pop("normalization"))
        data.setdefault("global_context", False)  # files written before the option existed
        data.setdefault("rigid_motion", False)
        data.setdefault("rigid_fit", False)
        data.setdefault("deformation_gate", False)
        data.setdefault("tool_contact", False)
        return cls(materials=tuple(materials), normalization=norm, **data)


@dataclass(frozen=True)
class TrainConfig:
    steps_ahead: int = 3  # K-step autoregressive loss with backpropagation through time (paper: 3)
    rollout_prefix: int = 0  # steps a window is first rolled out by the model itself, without gradient, at
    # the end of the curriculum (the pushforward trick), so the K loss steps start from states its own
    # rollouts reach. Off: with position targets, a prefix of 1-2 steps made the validation rollouts
    # worse at once (quick, seed 0: 32.1 mm at epoch 10, then 34.4 and 40.2 mm), as did backpropagating
    # through whole pushes (K growing to 10: 32 -> 53 mm); a rollout's drift is larger than a step,
    # so a target that undoes it asks for jumps no rope makes
    curriculum: tuple[float, float] = (0.5, 0.75)  # the prefix grows from 0 to rollout_prefix between these
    # fractions of the epochs: first a good one-step model, then robustness to its own errors
    batch_size: int = 16  # graphs per batch; 128 in the paper on a GPU; on a CPU budget more, smaller steps
    # learned more per second (measured: batch 16 at lr 2e-3 beat 32 at 1e-3 in the same wall time)
    learning_rate: float = 2e-3  # Adam (paper: 1e-3)
    lr_decay: float = 0.1  # final learning rate as a fraction of the first (exponential decay)
    epochs: int = 20  # passes over the training windows; the paper's 100k iterations are a GPU budget
    noise: float = 4.8e-3  # m, std of the random walk on input histories at the newest position (GNS):
    # robustness to the model's own errors; the best of 0.6-9.6 mm at quick on the tuning data: less left
    # stiff ropes' rollouts worse with the true φ than without, more drowned φ's effect (bench/README.md)
    noise_low: float = 6e-4  # m: each deformable object's walk std drawn log-uniformly in [noise_low, noise] (none when
    # noise_low >= noise). A model trained on rough histories alone never met the clean ones estimation feeds
    # it: on the tuning data (quick, data seed 0) the range lifted stiffness's Spearman from 3 pushes from
    # 0.56 to 0.81 and cut the held-out error after adaptation 27.9 -> 24.7 mm; rollouts with the true φ
    # went 27.0 -> 28.2 mm (Separate GNN 29.5); 1.2-9.6 mm was worse on both (bench/README.md)
    rigid_noise: float = 0.0  # m, RMS displacement of a random walk of each object as a whole on its input
    # history (per-particle noise averages out over an object, a rollout's drift does not); off for rope:
    # 1 mm made the stiffest quartile's rollouts worse (bench/README.md)
    validation_fraction: float = 0.1  # of episodes, split by object, never by frame
    test_fraction: float = 0.2  # held-out objects (200 of the paper profile's 1000)
    split_seed: int = 0  # permutation of episodes into train/validation/test
    seed: int = 0  # initialization and batch order
    threads: int = 2  # torch intra-op threads: the machine has 2 cores
    device: str = "auto"  # a CUDA GPU when torch sees one (or $ADAPTIGRAPH_DEVICE), else the CPU


# The ablation's variants differ only in what conditions the model (paper, Sec. IV and appendix A).
VARIANTS = {
    "ours": {"use_material": True, "use_properties": True},  # material- and φ-conditioned
    "separate_gnn": {"use_material": True, "use_properties": False},  # one per material, no φ
    "unified_gnn": {"use_material": False, "use_properties": False},  # one for all materials, no φ
}

WARM_START_EPOCHS = 0.4  # of the profile's epochs, for a model warm-started from one trained on the same
# material (retraining after an effect was added): it starts from what the base model learned


def warm_epochs(epochs: int) -> int:
    """The epochs of a warm start for a profile of `epochs` epochs."""
    return max(1, math.ceil(WARM_START_EPOCHS * epochs))


def profile_budget(material: Material, profile: str) -> tuple[TrainConfig, dict]:
    """The training budget and model size the registry declares for `material`'s data `profile` (its
    `training` and `model`); an unknown profile or setting is a RegistryError naming it."""
    spec = get_profile(material, profile)
    for section, known in (("training", TrainConfig), ("model", ModelConfig)):
        fields = {f.name for f in dataclasses.fields(known)} - {"materials", "seed"}
        for key in getattr(spec, section):
            if key not in fields:
                raise RegistryError(f"material {material.name!r}: profiles.{profile}.{section}.{key}: not a "
                                    f"{known.__name__} setting (known: {', '.join(sorted(fields))})")
    return TrainConfig(**spec.training), dict(spec.model)


def training_settings(material: Material, profile: str, epochs: int | None, seed: int,
                      warm: bool = False) -> tuple[dict, dict]:
    """`material`'s profile budget and model size (`profile_budget`) as plain dicts (TrainConfig fields, model
    overrides); `epochs` overrides the budget; `warm`: fewer epochs for a warm start (`warm_epochs`)."""
    config, overrides = profile_budget(material, profile)
    if not epochs and warm:
        epochs = warm_epochs(config.epochs)
    config = dataclasses.replace(config, seed=seed, **({"epochs": epochs} if epochs else {}))
    return dataclasses.asdict(config), dict(overrides)


def joint_training_settings(materials: list[Material], profile: str, epochs: int | None, seed: int,
                            warm: bool = False) -> tuple[dict, dict]:
    """`training_settings` of one model over several materials: the registry declares a budget per
    material, so theirs must agree (a RegistryError naming the settings that differ otherwise)."""
    first, *rest = [training_settings(m, profile, epochs, seed, warm) for m in materials]
    for material, other in zip(materials[1:], rest):
        differ = sorted(f"{part}.{k}" for part, a, b in (("training", first[0], other[0]), ("model", first[1], other[1]))
                        for k in set(a) | set(b) if a.get(k) != b.get(k))
        if differ:
            raise RegistryError(f"materials {materials[0].name!r} and {material.name!r} declare different budgets for "
                                f"profile {profile!r} ({', '.join(differ)}): a model over both needs one")
    return first
