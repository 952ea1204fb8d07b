"""Model artifacts: a folder with ``weights.pt`` (a torch state_dict) and ``model.json``.

``model.json`` holds the format and version, the architecture, the
normalisation, the state and input names, the tick period and integrator
sub-steps the model was trained with, the sha256 of the weights file, the
fingerprint and split of the training data, every training setting, the
training history and the evaluation metrics. :func:`load_artifact` checks all
of it and raises :class:`ModelArtifactError` naming the folder and the
problem: a missing or unreadable file, a weights file that does not match
its recorded hash (corrupt, or swapped), names or shapes that do not match
this code. The default model ships inside the package (``models/default``).
No rclpy here.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nnmpc_controller.errors import ModelArtifactError
from nnmpc_controller.learning.neural_ode import ModelConfig, NeuralModel, Normalisation, RigidBody, build_network
from quad_common import INPUT_NAMES, STATE_NAMES
from quad_common.errors import ConfigError, VehicleError
from quad_common.vehicle import DEFAULT_VEHICLE, Vehicle, load_vehicle

__all__ = [
    "ARTIFACT_FORMAT",
    "ARTIFACT_VERSION",
    "LoadedModel",
    "ModelArtifactError",
    "artifact_vehicle",
    "default_model_path",
    "load_artifact",
    "load_network",
    "save_artifact",
    "shipped_models",
    "update_metrics",
    "vehicle_identity",
]

ARTIFACT_FORMAT = "nnmpc-neural-ode"
ARTIFACT_VERSION = 1
WEIGHTS_FILE = "weights.pt"
META_FILE = "model.json"
REQUIRED_KEYS = (
    "format",
    "version",
    "model_id",
    "architecture",
    "normalisation",
    "state_names",
    "input_names",
    "dt",
    "substeps",
    "weights_sha256",
)


@dataclass(frozen=True)
class LoadedModel:
    """A checked artifact: the float64 model for control and evaluation, and its metadata."""

    path: Path
    model: NeuralModel
    meta: dict[str, Any]

    @property
    def model_id(self) -> str:
        return str(self.meta["model_id"])

    @property
    def dt(self) -> float:
        return float(self.meta["dt"])

    @property
    def substeps(self) -> int:
        return int(self.meta["substeps"])

    @property
    def input_lag_s(self) -> float:
        """The motor time constant its inputs went through in training (:mod:`~nnmpc_controller.learning.motor_lag`:
        each tick's mean thrust through the lag); 0: the commands as recorded (every model before it existed)."""
        return float(self.meta.get("data", {}).get("input_motor_lag_s", 0.0))

    def split_hashes(self) -> dict[str, list[str | None]]:
        """Each role's (train, validation, test) flights by their arrays' hash: ``data.split_sha256``, or for a
        model from before it, ``data.split``'s names looked up by file name in ``data.per_flight_sha256`` (None
        where a name has none; two bags of one file name share one entry there)."""
        data = self.meta.get("data", {})
        if "split_sha256" in data:
            return {role: list(hashes) for role, hashes in data["split_sha256"].items()}
        by_name = data.get("per_flight_sha256", {})
        return {role: [by_name.get(Path(n).name) for n in names] for role, names in data.get("split", {}).items()}

    @property
    def vehicle(self) -> dict[str, str]:
        """``{"name", "hash", "source"}`` of the vehicle it was trained on (an artifact from before vehicles
        existed was trained on the paper's, and says so)."""
        return artifact_vehicle(self.meta)

    def vehicle_record(self) -> Vehicle:
        """The vehicle file it was trained on, found by its recorded source, else by its name; hash checked."""
        mine = self.vehicle
        for where in dict.fromkeys((mine["source"], mine["name"])):
            try:
                vehicle = load_vehicle(where)
            except VehicleError:
                continue
            if vehicle.content_hash() == mine["hash"]:
                return vehicle
        raise ModelArtifactError(
            self.path,
            f"trained on vehicle {mine['name']!r} (hash {mine['hash'][:12]}, from {mine['source']}), and no vehicle "
            "file of that content is found there or by that name: give it with --vehicle PATH",
        )

    def check_vehicle(self, vehicle: Vehicle) -> None:
        """Refuse flying this model on another vehicle than it learned, naming both (ModelArtifactError)."""
        mine = self.vehicle
        if mine["hash"] != vehicle.content_hash():
            raise ModelArtifactError(
                self.path,
                f"trained on vehicle {mine['name']!r} (hash {mine['hash'][:12]}), but the vehicle flown is "
                f"{vehicle.name!r} (hash {vehicle.content_hash()[:12]}): a model learns one vehicle; train one "
                f"for {vehicle.name!r} (nnmpc collect --vehicle ... and nnmpc train)",
            )


def vehicle_identity(vehicle: Vehicle, source: str | None = None) -> dict[str, str]:
    """What an artifact stores of its vehicle: name, content hash and where it was loaded from."""
    return {"name": vehicle.name, "hash": vehicle.content_hash(), "source": source or vehicle.name}


def artifact_vehicle(meta: dict[str, Any]) -> dict[str, str]:
    """The ``vehicle`` entry of a model.json; the paper's for artifacts written before the entry existed."""
    entry = meta.get("vehicle")
    if entry is None:
        return vehicle_identity(load_vehicle(DEFAULT_VEHICLE))
    return {"name": str(entry["name"]), "hash": str(entry["hash"]), "source": str(entry.get("source", entry["name"]))}


def default_model_path(vehicle: Vehicle | None = None, plant: str = "builtin") -> Path:
    """The shipped model for ``vehicle`` flown on ``plant`` (trained by the commands in the README).

    The paper's vehicle (``None``) gets ``models/default``, whatever the plant: it is the only model of that
    vehicle the paper's experiments fly. Another vehicle gets the shipped folder whose ``model.json`` records that
    vehicle (by content hash) and ``plant``, else one of that vehicle on another plant; a vehicle no shipped
    model learned is refused (ModelArtifactError naming it and what is shipped), never flown on another
    vehicle's model.
    """
    default = Path(str(resources.files("nnmpc_controller").joinpath("models/default")))
    if vehicle is None or vehicle.content_hash() == load_vehicle(DEFAULT_VEHICLE).content_hash():
        return default
    metas = {name: (path, _read_meta(path)) for name, path in shipped_models().items()}
    learned = [
        (str(meta.get("plant", "builtin")) == plant, path)
        for path, meta in metas.values()
        if artifact_vehicle(meta)["hash"] == vehicle.content_hash()
    ]
    if learned:
        return max(learned, key=lambda entry: entry[0])[1]  # the plant's own first, then by name
    described = ", ".join(
        f"{name} ({artifact_vehicle(meta)['name']}, {meta.get('plant', 'builtin')})"
        for name, (_, meta) in metas.items()
    )
    raise ModelArtifactError(
        default.parent,
        f"no shipped model learned vehicle {vehicle.name!r} (hash {vehicle.content_hash()[:12]}); shipped: "
        f"{described}. Train one (nnmpc collect --vehicle {vehicle.name} ..., nnmpc train) and give it with --model",
    )


def shipped_models() -> dict[str, Path]:
    """Every model folder shipped with the package, by name."""
    root = Path(str(resources.files("nnmpc_controller").joinpath("models")))
    return {p.name: p for p in sorted(root.iterdir()) if (p / META_FILE).is_file()} if root.is_dir() else {}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_artifact(
    out: Path | str,
    net: Any,
    *,
    dt: float,
    substeps: int,
    data: dict[str, Any],
    training: dict[str, Any],
    history: list[dict[str, Any]] | None = None,
    metrics: dict[str, Any] | None = None,
    vehicle: dict[str, str] | None = None,
    plant: str = "builtin",
) -> Path:
    """Write ``net`` (from :func:`~nnmpc_controller.learning.neural_ode.build_network`) and its metadata to ``out``."""
    import torch

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # Both files are written under temporary names and renamed at the end, so a failure
    # midway never leaves new weights next to an old model.json (or the reverse).
    weights = out / (WEIGHTS_FILE + ".tmp")
    torch.save(net.state_dict(), weights)
    digest = _sha256(weights)
    config: ModelConfig = net.config
    norm = Normalisation.of_network(net)
    meta = {
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "model_id": f"{config.structure}-{digest[:12]}",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "architecture": config.to_json(),
        "normalisation": {k: list(getattr(norm, k)) for k in Normalisation.FIELDS},
        "state_names": list(STATE_NAMES),
        "input_names": list(INPUT_NAMES),
        "dt": float(dt),
        "substeps": int(substeps),
        "vehicle": vehicle or vehicle_identity(load_vehicle(DEFAULT_VEHICLE)),
        "plant": plant,
        "weights_file": WEIGHTS_FILE,
        "weights_sha256": digest,
        "parameter_count": int(sum(p.numel() for p in net.parameters())),
        "data": data,
        "training": training,
        "history": history or [],
        "metrics": metrics or {},
    }
    try:
        text = json.dumps(meta, indent=1, allow_nan=False)
    except ValueError as exc:
        weights.unlink()
        raise ModelArtifactError(out, f"metadata has a non-finite number, nothing written ({exc})") from exc
    (out / (META_FILE + ".tmp")).write_text(text)
    weights.replace(out / WEIGHTS_FILE)
    (out / (META_FILE + ".tmp")).replace(out / META_FILE)
    return out


def update_metrics(path: Path | str, metrics: dict[str, Any]) -> None:
    """Store evaluation metrics in an artifact's ``model.json`` (the weights are untouched)."""
    path = Path(path)
    meta = _read_meta(path)
    meta["metrics"] = metrics
    (path / META_FILE).write_text(json.dumps(meta, indent=1, allow_nan=False))


def _read_meta(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise ModelArtifactError(path, "no such folder")
    if not path.is_dir():
        raise ModelArtifactError(path, "not a folder (a model is a folder with model.json and weights.pt)")
    meta_file = path / META_FILE
    if not meta_file.is_file():
        raise ModelArtifactError(path, f"{META_FILE} is missing")
    try:
        meta = json.loads(meta_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelArtifactError(path, f"{META_FILE} is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise ModelArtifactError(path, f"{META_FILE} is not a JSON object")
    return meta


def _check_meta(path: Path, meta: dict[str, Any]) -> tuple[ModelConfig, Normalisation]:
    missing = [k for k in REQUIRED_KEYS if k not in meta]
    if missing:
        raise ModelArtifactError(path, f"{META_FILE} lacks {', '.join(missing)}")
    if meta["format"] != ARTIFACT_FORMAT:
        raise ModelArtifactError(path, f"format {meta['format']!r} is not {ARTIFACT_FORMAT!r}")
    if meta["version"] != ARTIFACT_VERSION:
        raise ModelArtifactError(path, f"version {meta['version']!r}; this code reads version {ARTIFACT_VERSION}")
    if meta["state_names"] != list(STATE_NAMES):
        raise ModelArtifactError(path, f"state names {meta['state_names']} differ from this code's {list(STATE_NAMES)}")
    if meta["input_names"] != list(INPUT_NAMES):
        raise ModelArtifactError(path, f"input names {meta['input_names']} differ from this code's {list(INPUT_NAMES)}")
    dt, substeps = meta["dt"], meta["substeps"]
    if not (type(dt) in (int, float) and math.isfinite(dt) and dt > 0):  # type(): a JSON true is not a number here
        raise ModelArtifactError(path, f"dt {dt!r} must be a positive number")
    if not (type(substeps) is int and substeps >= 1):
        raise ModelArtifactError(path, f"substeps {substeps!r} must be a positive integer")
    entry = meta.get("vehicle")
    if entry is not None and not (
        isinstance(entry, dict) and all(isinstance(entry.get(k), str) and entry[k] for k in ("name", "hash"))
    ):
        raise ModelArtifactError(path, f"vehicle {entry!r} must be an object with text 'name' and 'hash'")
    if meta.get("weights_file", WEIGHTS_FILE) != WEIGHTS_FILE:
        raise ModelArtifactError(
            path, f"weights_file {meta.get('weights_file')!r}: must be {WEIGHTS_FILE!r}, inside the folder"
        )
    arch = meta["architecture"]
    try:
        if not isinstance(arch, dict):
            raise ConfigError("architecture is not an object")
        hidden = arch["hidden"]
        if not (isinstance(hidden, list) and all(type(h) is int for h in hidden)):
            raise ConfigError(f"hidden sizes {hidden!r} must be a list of integers")
        rigid = RigidBody.from_json(arch["rigid_body"]) if "rigid_body" in arch else None
        config = ModelConfig(str(arch["structure"]), tuple(hidden), str(arch["activation"]), rigid_body=rigid)
        if arch.get("features") != config.feature_record:
            raise ConfigError(f"features {arch.get('features')} are not this code's ({config.feature_record})")
        n = meta["normalisation"]
        if not (isinstance(n, dict) and all(isinstance(n.get(k), list) for k in Normalisation.FIELDS)):
            raise ConfigError("normalisation needs lists in_mean, in_std, out_mean, out_std")
        norm = Normalisation(*(tuple(float(v) for v in n[k]) for k in Normalisation.FIELDS))
        norm.check(config)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ModelArtifactError(path, f"architecture or normalisation is invalid: {exc}") from exc
    except Exception as exc:
        raise ModelArtifactError(path, f"model.json is malformed: {exc!r}") from exc
    return config, norm


def _layer_cache(meta: dict[str, Any]) -> Path | None:
    """Where the float64 layers of the weights with ``meta``'s sha256 are kept once checked:
    ``$NNMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/nnmpc`` or ``~/.cache/nnmpc``; None without a home."""
    import os

    root = os.environ.get("NNMPC_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "nnmpc"
    )
    digest = str(meta.get("weights_sha256", ""))
    if not digest or root.startswith("~"):
        return None
    return Path(root) / "layers" / f"{digest}.npz"


def _cached_model(path: Path, meta: dict[str, Any]) -> NeuralModel | None:
    """The model from the layer cache, if it holds these weights (the file's digest checked first); else None."""
    cache = _layer_cache(meta)
    if cache is None or not cache.is_file():
        return None
    config, meta_norm = _check_meta(path, meta)
    weights = path / WEIGHTS_FILE
    if not weights.is_file() or _sha256(weights) != meta["weights_sha256"]:
        return None  # the full load says what is wrong
    try:
        with np.load(cache) as saved:
            norm = Normalisation(*(tuple(float(v) for v in saved[k]) for k in Normalisation.FIELDS))
            layers = [(saved[f"w{i}"], saved[f"b{i}"]) for i in range(len(config.layer_sizes) - 1)]
        for k in Normalisation.FIELDS:  # as load_network checks the weights' buffers against model.json
            if not np.allclose(getattr(norm, k), np.array(getattr(meta_norm, k), dtype=np.float32)):
                return None
        return NeuralModel(config, norm, layers, model_id=str(meta["model_id"]))
    except (OSError, KeyError, ValueError, ConfigError):  # unreadable or not these layers: load in full
        return None


def _store_layers(meta: dict[str, Any], model: NeuralModel) -> None:
    """Keep the checked model's float64 layers and normalisation for :func:`_cached_model` (best effort)."""
    import os

    cache = _layer_cache(meta)
    if cache is None:
        return
    arrays = {k: np.array(getattr(model.norm, k)) for k in Normalisation.FIELDS}
    for i, (w, b) in enumerate(zip(model.weights, model.biases)):
        arrays[f"w{i}"], arrays[f"b{i}"] = w, b
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_name(f"{cache.stem}.{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as allow_pickle
        os.replace(tmp, cache)
    except OSError:  # a read-only home: every load is a full one
        pass


def _read_weights(path: Path, meta: dict[str, Any]) -> dict[str, Any]:
    import torch

    weights = path / WEIGHTS_FILE
    if not weights.is_file():
        raise ModelArtifactError(path, f"{weights.name} is missing")
    digest = _sha256(weights)
    if digest != meta["weights_sha256"]:
        raise ModelArtifactError(
            path,
            f"{weights.name} has sha256 {digest[:12]}..., {META_FILE} records {str(meta['weights_sha256'])[:12]}... (corrupt or swapped)",
        )
    try:
        state = torch.load(weights, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ModelArtifactError(path, f"{weights.name} cannot be read by torch ({exc})") from exc
    if not isinstance(state, dict):
        raise ModelArtifactError(path, f"{weights.name} is not a state_dict")
    return state


def load_network(path: Path | str) -> Any:
    """The torch module of an artifact (for fine-tuning or torch-side evaluation), checked like :func:`load_artifact`."""
    path = Path(path)
    meta = _read_meta(path)
    config, norm = _check_meta(path, meta)
    state = _read_weights(path, meta)
    net = build_network(config, norm)
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in state.items()}
    if expected != got:
        diff = sorted(set(expected.items()) ^ set(got.items()))[:4]
        raise ModelArtifactError(
            path, f"weights do not fit the architecture in {META_FILE} (first differences: {diff})"
        )
    net.load_state_dict(state)
    for name in Normalisation.FIELDS:
        if not np.allclose(getattr(net, name).numpy(), np.array(getattr(norm, name), dtype=np.float32)):
            raise ModelArtifactError(path, f"the weights' {name} buffer disagrees with {META_FILE}'s normalisation")
    return net


def load_artifact(path: Path | str | None = None, vehicle: Vehicle | None = None) -> LoadedModel:
    """Load and check a model folder (default: the shipped model) as a float64 :class:`NeuralModel`.

    With ``vehicle``, a model trained on another vehicle is refused (ModelArtifactError naming both).
    The float64 layers of weights already checked once come from :func:`_layer_cache` (no torch import,
    which is most of a controller's start-up); the weights file's sha256 is checked against
    ``model.json`` every time.
    """
    path = default_model_path() if path is None else Path(path)
    meta = _read_meta(path)
    cached = _cached_model(path, meta)
    if cached is not None:
        model = cached
    else:
        net = load_network(path)
        try:
            model = NeuralModel.from_network(net, model_id=str(meta["model_id"]))
        except ValueError as exc:
            raise ModelArtifactError(path, str(exc)) from exc
        _store_layers(meta, model)
    loaded = LoadedModel(path, model, meta)
    if vehicle is not None:
        loaded.check_vehicle(vehicle)
    return loaded
