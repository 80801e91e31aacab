"""Every config a user can write parses to a fixed Problem, task set and run settings: a sha256 over the packed
problem (every kernel array), the Problem's and the TSHC settings' repr and the run settings, per example config
and per config that leaves a built-in plant's declarations to their defaults. The values are fixed here: a change
that alters what a config means changes them."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from tshc.files.config import load_config, parse_config
from tshc.plants import load_plant_ref

REPO = Path(__file__).resolve().parents[1]


def digest(spec) -> str:
    """The first 16 hex digits of a sha256 over everything the run is made of."""
    if getattr(spec, "is_gym", False):
        return gym_digest(spec)
    h = hashlib.sha256()
    for name, v in spec.problem.pack()._asdict().items():
        if isinstance(v, np.ndarray):
            h.update(f"{name}:{v.dtype}:{v.shape}".encode())
            h.update(np.ascontiguousarray(v).tobytes())
        else:
            h.update(f"{name}={v!r}".encode())
    h.update(repr(spec.problem).encode())
    h.update(repr(spec.tshc).encode())
    h.update(f"{spec.seed}|{spec.backend}|{spec.precision}".encode())
    return h.hexdigest()[:16]


def gym_digest(spec) -> str:
    """:func:`digest` of a ``[gym]`` run: every field of the GymProblem (a callable success rule by its
    module:qualname), the TSHC settings, the run settings, the workers and the config it records."""
    p = spec.problem
    success = p.success if isinstance(p.success, str) else f"{p.success.__module__}:{p.success.__qualname__}"
    fields = (
        p.env_id,
        p.env_kwargs,
        p.tasks,
        p.network,
        p.obs_scale,
        success,
        p.t_goal,
        p.n_obs,
        p.n_act,
        p.action_low,
        p.action_high,
        p.action_dtype,
        p.max_episode_steps,
        p.n_params,
    )
    h = hashlib.sha256()
    for v in fields:
        h.update(f"{v!r}|".encode())
    h.update(repr(spec.tshc).encode())
    h.update(f"{spec.seed}|{spec.backend}|{spec.precision}|{spec.workers}|{spec.allow_import!r}".encode())
    h.update(json.dumps(spec.raw, sort_keys=True).encode())
    h.update(json.dumps(spec.fingerprint(), sort_keys=True).encode())
    return h.hexdigest()[:16]


DIGESTS = {
    "examples/commonroad_bmw320i.toml": "05c42b3ec92f7f15",
    "examples/exp2.toml": "c7eed5f9d2235f9e",
    "examples/exp3.toml": "79ee763a1c7bdbdf",
    "examples/exp4.toml": "bb3c699bfced570a",
    "examples/exp5_grid.toml": "ad85b49c77f79a12",
    "examples/parking_bay.toml": "783fcc0c4d20624d",
    "examples/parking_parallel.toml": "818366a1b394653a",
    "examples/quadrotor2d.toml": "90e00410df436624",
    "src/tshc/experiments/exp2.toml": "c7eed5f9d2235f9e",
    "src/tshc/experiments/exp3.toml": "79ee763a1c7bdbdf",
    "src/tshc/experiments/exp4.toml": "bb3c699bfced570a",
    "<default>": "abb0fa8034d32a87",
    "empty": "aa68931d59adcc45",
    "cartpole": "fcdc67de0ae257ad",
    "cartpole_list": "c121632f5ada85a6",
    "cartpole_stab": "56d829bdd611c78c",
    "cartpole_rich": "00b9d893230c5e6f",
    "bike_gd": "d411002d8d12db66",
    "bike_gears": "df319d2578317f94",
    "bike_tol": "08572833e4d26e7d",
    "bike_list": "61d81fd8a4e079df",
    "bike_park": "35d430bd9e80244e",
    "single_track": "f5ffd3feb4470fd3",
    "single_track_vvc": "1d1eafc3ed770105",
    "examples/mountaincar.toml": "f767d05733526f17",
    "gym_tasks": "49480573f4ec0484",
    "gym_pendulum": "36e403b7e795e9ea",
    "gym_callable": "5406447b0a38e41f",
}

DOCS = {
    "empty": {},
    "cartpole": {"model": {"name": "cartpole"}},
    "cartpole_list": {
        "model": {"name": "cartpole"},
        "tasks": {"kind": "list", "task": [{"start": [0, 0, 3, 0], "goal": [0, 0, 0, 0]}]},
    },
    "cartpole_stab": {
        "model": {"name": "cartpole"},
        "tasks": {"kind": "cartpole", "names": ["stabilise"], "theta0_deg": -3.0, "t_max": 40, "t_goal": 20},
        "tolerance": {"angle_deg": 20.0},
    },
    "cartpole_rich": {
        "model": {"name": "cartpole", "params": {"force_max": 5.0}},
        "reward": "rich",
        "network": {"kind": "gru", "layers": [5, 4, 3, 1]},
    },
    "bike_gd": {
        "features": {"name": "goal_delta"},
        "network": {"layers": [4, 8, 2]},
        "vvc": {"kind": "spatial", "radius": 3.0},
    },
    "bike_gears": {
        "model": {"params": {"gears": [[-2.0, 0.0], [0.0, 5.0]]}},
        "network": {"layers": [5, 8, 4]},
        "tasks": {"step_deg": 45.0, "t_goal": 3},
    },
    "bike_tol": {
        "tolerance": {"distance": 0.5, "heading_deg": 3.0},
        "tasks": {"psi_goal_deg": [10.0, -20.0]},
        "vvc": {"kind": "none"},
    },
    "bike_list": {
        "tasks": {
            "kind": "list",
            "t_max": 100,
            "task": [{"start": [0, 0, 0, 0], "goal": [3, 1, 0.2, 0], "workspace": [-5, 5, -5, 5]}],
        }
    },
    "bike_park": {
        "tasks": {"kind": "parking", "scenario": "bay", "nx": 2, "ny": 2},
        "model": {"params": {"body_front": 4.0}},
    },
    "single_track": {
        "model": {"name": "single_track"},
        "tolerance": {"distance": 0.3, "heading": 0.02, "speed": 1.0},
        "tasks": {"task": [{"start": [0, 0, 0, 0, 0, 0, 0], "goal": [2, 0, 0, 0, 0, 0, 0]}]},
    },
    "single_track_vvc": {
        "model": {"name": "single_track", "params": {"vehicle": 1}},
        "vvc": {"kind": "constant_margin"},
        "features": {"name": "st_goal_delta"},
        "network": {"layers": [4, 6, 2]},
        "tolerance": {"distance": 0.3, "heading": 0.02, "speed": 1.0},
        "tasks": {"kind": "list", "task": [{"start": [0, 0, 0, 0, 0, 0, 0], "goal": [2, 0, 0, 0, 0, 0, 0]}]},
    },
}

#: ``[gym]`` configs (Gymnasium's own envs): task lists with options, env defaults, recurrent networks, a callable
#: success rule (its import allowed), each with ``allow_import`` as :func:`parse_config` gets it
GYM_DOCS = {
    "gym_tasks": (
        {
            "gym": {
                "env_id": "MountainCarContinuous-v0",
                "env_kwargs": {"goal_velocity": 0.0},
                "tasks": [{"seed": 3, "options": {"low": -0.5, "high": -0.45}}, {"seed": 4, "max_steps": 300}],
                "max_steps": 500,
                "obs_scale": [1.0, 0.1],
            },
            "network": {"layers": [2, 3, 1]},
            "tshc": {"n": 8, "n_iter": 2},
            "run": {"seed": 7, "backend": "gym"},
        },
        (),
    ),
    "gym_pendulum": (
        {
            "gym": {"env_id": "Pendulum-v1", "seeds": [5, 6, 7], "success": "info:upright", "t_goal": 3, "workers": 3},
            "network": {"kind": "gru", "layers": [3, 4, 2, 1]},
        },
        (),
    ),
    "gym_callable": (
        {
            "gym": {"env_id": "Pendulum-v1", "seeds": [0], "success": {"callable": "math:isfinite"}},
            "network": {"layers": [3, 1]},
            "run": {"precision": "float64"},
        },
        ("math:isfinite",),
    ),
}


@pytest.mark.parametrize("name", [k for k in DIGESTS if k.endswith(".toml")])
def test_example_config_parses_to_the_same_problem(name: str) -> None:
    load_plant_ref(str(REPO / "examples/plants/quadrotor2d.py"))
    if "[gym]" in (REPO / name).read_text(encoding="utf-8"):
        pytest.importorskip("gymnasium")
    assert digest(load_config(REPO / name)) == DIGESTS[name]


def test_default_config_parses_to_the_same_problem() -> None:
    assert digest(load_config(None)) == DIGESTS["<default>"]


@pytest.mark.parametrize("name", list(DOCS))
def test_plant_defaults_give_the_same_problem(name: str) -> None:
    assert digest(parse_config(DOCS[name])) == DIGESTS[name]


@pytest.mark.parametrize("name", list(GYM_DOCS))
def test_gym_configs_give_the_same_run(name: str) -> None:
    pytest.importorskip("gymnasium")
    doc, allow = GYM_DOCS[name]
    assert digest(parse_config(doc, allow_import=allow)) == DIGESTS[name]


def test_every_example_config_is_covered() -> None:
    found = {
        str(p.relative_to(REPO)) for p in (*REPO.glob("examples/*.toml"), *REPO.glob("src/tshc/experiments/*.toml"))
    }
    skipped = {"examples/robust_bicycle.toml", "examples/robust_cartpole.toml"}
    assert found - skipped == {k for k in DIGESTS if k.endswith(".toml")}
