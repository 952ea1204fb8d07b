"""The CLI's option defaults are the dataclasses' (and keyword arguments'): one source, no drift.

Each row says which field an option fills and how the parsed value becomes the
field's value (the same conversion the subcommand's ``run`` makes). A new option
with a default must be added here or to ``CLI_ONLY``, so none escapes the check.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from nnmpc_controller.analysis.bench import run_bench
from nnmpc_controller.analysis.bench_controllers import ControllerBenchSpec
from nnmpc_controller.analysis.experiments import PaperExperimentSpec
from nnmpc_controller.analysis.speed_sweep import SweepSpec
from nnmpc_controller.bags.replay import ReplaySpec
from nnmpc_controller.execution import Execution
from nnmpc_controller.learning.collect import CollectSpec
from nnmpc_controller.learning.evaluation import eval_model
from nnmpc_controller.learning.training import TrainConfig, train_artifact
from nnmpc_controller.tools.cli import build_parser
from nnmpc_controller.tools.cli.defaults import field_default, kwarg_default, number, numbers
from nnmpc_controller.tools.launcher import FlightSpec
from nnmpc_controller.viz.layout import build_layout

# the arguments each subcommand requires, so that everything else is at its default
REQUIRED = {
    "fly": [],
    "report": ["a.mcap", "--out", "o"],
    "replay": ["a.mcap"],
    "recover": ["a.mcap", "--out", "o"],
    "collect": ["--out", "o"],
    "train": ["--data", "d", "--out", "o"],
    "eval-model": ["--data", "d", "--out", "o"],
    "bench": [],
    "experiment": ["paper", "--out", "o"],
    "layout": [],
}

same: Callable[[Any], Any] = lambda v: v  # noqa: E731
as_tuple: Callable[[Any], Any] = tuple
split: Callable[[Any], Any] = lambda v: tuple(v.split(","))  # noqa: E731

# (subcommand, option dest) -> (where the default lives, its name, parsed value -> field value)
BACKED: dict[tuple[str, str], tuple[Any, str, Callable[[Any], Any]]] = {
    ("fly", "trajectory"): (FlightSpec, "trajectory", same),
    ("fly", "controller"): (FlightSpec, "controller", same),
    ("fly", "model"): (FlightSpec, "model", same),
    ("fly", "duration"): (FlightSpec, "duration", same),
    ("fly", "mode"): (FlightSpec, "mode", same),
    ("fly", "bag"): (FlightSpec, "bag", Path),
    ("fly", "time_scale"): (FlightSpec, "time_scale", same),
    ("fly", "vehicle"): (FlightSpec, "vehicle", same),
    ("fly", "plant"): (FlightSpec, "plant", same),
    ("fly", "rate_hz"): (FlightSpec, "rate_hz", same),
    ("fly", "viz"): (FlightSpec, "viz", same),
    ("fly", "viz_port"): (FlightSpec, "viz_port", same),
    ("fly", "compose"): (FlightSpec, "compose", same),
    ("collect", "vehicle"): (CollectSpec, "vehicle", same),
    ("collect", "plant"): (CollectSpec, "plant", same),
    ("collect", "rate_hz"): (CollectSpec, "rate_hz", same),
    ("replay", "rate"): (ReplaySpec, "rate", same),
    ("replay", "topics"): (ReplaySpec, "topics", as_tuple),
    ("replay", "loop"): (ReplaySpec, "loop", same),
    ("replay", "clock"): (ReplaySpec, "clock", same),
    ("replay", "strict"): (ReplaySpec, "strict", same),
    **{
        ("collect", n): (CollectSpec, n, same)
        for n in (
            "flights",
            "seed",
            "duration",
            "yaw_amplitude",
            "f_max",
            "xy_span",
            "z_center",
            "z_amplitude",
            "controller",
            "model",
        )
    },
    ("collect", "dither"): (CollectSpec, "dither_std", same),
    ("collect", "v_max"): (CollectSpec, "v_max", as_tuple),
    ("collect", "a_max"): (CollectSpec, "a_max", as_tuple),
    ("collect", "no_aero"): (CollectSpec, "aerodynamics", lambda v: not v),
    ("collect", "separate_processes"): (CollectSpec, "compose", lambda v: not v),
    **{
        ("train", n): (TrainConfig, n, same)
        for n in (
            "structure",
            "window",
            "stride",
            "substeps",
            "batch_size",
            "weight_decay",
            "warm_start_steps",
            "max_epochs",
            "patience",
            "max_minutes",
            "seed",
            "threads",
            "lr_warmup_batches",
        )
    },
    ("train", "hidden"): (TrainConfig, "hidden", as_tuple),
    ("train", "curriculum"): (TrainConfig, "curriculum", as_tuple),
    ("train", "lr"): (TrainConfig, "learning_rate", same),
    ("train", "init"): (TrainConfig, "init", lambda v: str(v) if v else ""),
    ("train", "split_seed"): (train_artifact, "split_seed", same),
    ("train", "resplit"): (train_artifact, "keep_split", lambda v: not v),
    ("eval-model", "stride"): (eval_model, "stride", same),
    ("eval-model", "store"): (eval_model, "store_in_artifact", same),
    ("bench", "controllers"): (ControllerBenchSpec, "controllers", split),
    ("bench", "trajectories"): (ControllerBenchSpec, "trajectories", split),
    ("bench", "duration"): (ControllerBenchSpec, "duration", same),
    ("bench", "model"): (ControllerBenchSpec, "model", same),
    ("bench", "quick"): (run_bench, "quick", same),
    ("bench", "wind"): (SweepSpec, "wind", same),
    ("bench", "seeds"): (SweepSpec, "seeds", as_tuple),
    **{
        ("experiment", n): (PaperExperimentSpec, n, same)
        for n in ("quick", "seed", "retrain", "model", "train_minutes")
    },
    ("experiment", "data"): (PaperExperimentSpec, "data", as_tuple),
    ("layout", "vehicle"): (build_layout, "vehicle", same),
    **{
        (command, dest): (Execution, name, same)
        for command in ("experiment", "collect", "bench", "train")
        for dest, name in (("workers", "workers"), ("ray_address", "address"))
    },
}

# options whose default belongs to the command line alone (no field fills them, or a flag like --quiet)
CLI_ONLY = {
    ("fly", "param"),
    ("fly", "params_file"),  # None: no file
    ("fly", "metrics"),
    ("fly", "quiet"),
    ("report", "quiet"),
    ("report", "vehicle"),  # "" = each bag's own vehicle
    ("replay", "quiet"),
    ("collect", "quiet"),
    ("train", "quiet"),
    ("train", "vehicle"),  # "" = the vehicle the bags record: checked in tests/nnmpc_controller/learning
    ("train", "sweep"),  # None: one model, no sweep
    ("eval-model", "vehicle"),  # "" = the vehicle the model records
    ("eval-model", "model"),  # eval_model's model_dir is positional: None is the shipped model there too
    ("bench", "what"),
    ("bench", "viewer"),  # bench_viz.DEFAULT_VIEWER, relative to the folder bench runs in
    ("bench", "vehicle"),  # a speed sweep's vehicle (the paper's: the paper-vehicle bench)
    ("bench", "plant"),  # SweepSpec's; the paper-vehicle bench flies the builtin plant
    ("bench", "rate_hz"),  # SweepSpec's
    ("bench", "speeds"),  # None: no sweep (SweepSpec's speeds when one is chosen otherwise)
    ("bench", "out"),
    ("experiment", "readme"),
    ("experiment", "quiet"),
    ("layout", "out"),  # "": print the layout
}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _default_of(where: Any, name: str) -> Any:
    return field_default(where, name) if isinstance(where, type) else kwarg_default(where, name)


@pytest.mark.parametrize("key", sorted(BACKED), ids=lambda k: f"{k[0]}--{k[1]}")
def test_parsed_default_is_the_field_default(key: tuple[str, str]) -> None:
    command, dest = key
    where, name, convert = BACKED[key]
    args = build_parser().parse_args([command, *REQUIRED[command]])
    assert convert(getattr(args, dest)) == _default_of(where, name)


def test_every_option_with_a_default_is_checked() -> None:
    seen: set[tuple[str, str]] = set()
    for command, sub in _subparsers().items():
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction) or action.required or action.dest in ("func",):
                continue
            if action.option_strings or action.nargs == "?":
                seen.add((command, action.dest))
    assert seen == set(BACKED) | CLI_ONLY


def _shown(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return numbers(value) if all(isinstance(v, (int, float)) for v in value) else " ".join(map(str, value))
    return number(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def test_help_texts_state_the_default_that_is_used() -> None:
    checked = 0
    for command, sub in _subparsers().items():
        for action in sub._actions:
            if (
                action.help
                and "default" in action.help
                and "(default:" not in action.help
                and "default: the shipped" not in action.help
            ):
                assert f"default {_shown(action.default)}" in action.help, (command, action.dest, action.help)
                checked += 1
    assert checked >= 25  # the fly, replay, collect, train, eval-model, bench and experiment figures


def test_train_hidden_help_names_the_paper_sizes() -> None:
    hidden = _subparsers()["train"]._option_string_actions["--hidden"]
    assert hidden.help == f"hidden layer sizes (default: the paper's {numbers(field_default(TrainConfig, 'hidden'))})"


def test_quick_help_is_read_from_the_quick_spec() -> None:
    quick = PaperExperimentSpec(quick=True)
    text = _subparsers()["experiment"]._option_string_actions["--quick"].help
    assert text == (
        f"CI-sized: {number(quick.duration)} s flights, {len(quick.sigmas)} disturbance levels x {quick.seeds} seeds, "
        f"{len(quick.horizons)} horizons"
    )


@pytest.mark.parametrize(
    "value, text",
    [
        (30.0, "30"),
        (1.0, "1"),
        (0.15, "0.15"),
        (0.4, "0.4"),
        (12.0, "12"),
        (2e-3, "2e-3"),
        (1e-7, "1e-7"),
        (24, "24"),
        (0, "0"),
    ],
)
def test_number_is_written_as_typed(value: float, text: str) -> None:
    assert number(value) == text


def test_numbers() -> None:
    assert numbers((6.0, 10.0)) == "6 10"
    assert numbers([24, 32, 64]) == "24 32 64"


def test_field_default_calls_the_factory_and_names_what_is_missing() -> None:
    assert field_default(FlightSpec, "params") == {}
    with pytest.raises(LookupError, match="nope"):
        field_default(FlightSpec, "nope")
    with pytest.raises(LookupError, match="out"):
        field_default(CollectSpec, "out")  # required: no default
    with pytest.raises(LookupError, match="sources"):
        kwarg_default(train_artifact, "sources")


def test_choices_are_the_specs() -> None:
    from nnmpc_controller.learning.neural_ode import STRUCTURES
    from nnmpc_controller.tools.launcher import MODES

    subs = _subparsers()
    assert subs["fly"]._option_string_actions["--mode"].choices == MODES == ("lockstep", "realtime")
    assert (
        tuple(subs["train"]._option_string_actions["--structure"].choices)
        == tuple(STRUCTURES)
        == ("blackbox", "graybox", "residual")
    )
