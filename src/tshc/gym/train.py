"""``tshc train`` of a Gymnasium plant: :class:`GymTrainSpec`, the run a ``[gym]`` config makes
(:func:`tshc.files.config.parse_config`), in the shape :func:`tshc.search.train.train` runs: its evaluator, its
controller file (re-simulated and verified from the written file) and its summary (docs/gym.md)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tshc.gym.certificate import gym_controller_dict, verify_gym_file, write_gym_controller
from tshc.gym.evaluator import GymStateEvaluator
from tshc.gym.plant import GymProblem

BACKEND = "gym"
PRECISION = "float64"


@dataclass(frozen=True)
class GymTrainSpec:
    """A validated ``[gym]`` training run, in the shape :func:`tshc.search.train.train` uses (a TrainSpec's fields)."""

    problem: GymProblem
    tshc: Any
    seed: int
    raw: dict
    source: str
    workers: int = 1
    allow_import: tuple[str, ...] = ()
    backend: str = BACKEND
    precision: str = PRECISION
    is_gym = True

    def fingerprint(self) -> dict:
        """What a resumed run must agree on: the config without ``gym.workers`` (which does not change results)."""
        cfg = json.loads(json.dumps(self.raw))
        cfg.get("gym", {}).pop("workers", None)
        return {"config": cfg, "seed": self.seed, "backend": self.backend, "precision": self.precision}

    def make_evaluator(self) -> GymStateEvaluator:
        return GymStateEvaluator(self.problem, self.workers)

    def write_controller(self, path: Path, theta: np.ndarray, training: dict | None) -> dict:
        """Simulate ``theta`` (in this process) and write its gym controller file."""
        doc = gym_controller_dict(self.problem, theta, training=training)
        write_gym_controller(path, doc)
        return doc

    def finish(self, out: Path, state: Any, book: dict, history: list[dict], compile_s: float) -> dict:
        """Write controller.json (re-simulated theta*), verify it from the file and write summary.json."""
        from tshc.files.runfiles import machine_info, run_summary, training_doc, write_json

        problem = self.problem
        theta, n_star, p_star, _ = state.best
        if theta is None:
            theta = np.zeros(problem.n_params)
        t_post = time.perf_counter()
        doc = self.write_controller(out / "controller.json", theta, training_doc(self, book))
        allowed = (doc["success"]["import_path"],) if doc["success"]["rule"] == "callable" else ()
        failures = verify_gym_file(out / "controller.json", allow_import=allowed)
        summary = run_summary(self, doc, book, history, compile_s, t_post, theta, n_star, p_star, failures)
        summary.update(
            env_id=problem.env_id,
            workers=self.workers,
            gymnasium_version=doc["gymnasium_version"],
            machine=machine_info(),
        )

        write_json(out / "summary.json", summary)
        return summary
