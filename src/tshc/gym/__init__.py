"""Gymnasium: any environment as a TSHC plant (docs/gym.md), and tshc problems as environments
(:mod:`tshc.gym.envs`, which imports gymnasium; nothing here does until a Gym problem is built).

- :mod:`tshc.gym.plant`: the env as a plant, :class:`GymProblem` and its tasks :class:`GymTask`;
- :mod:`tshc.gym.success`: the success rules, a predicate's import path and the consent to import one;
- :mod:`tshc.gym.evaluator`: the episodes, in this process or on a process pool (:class:`GymEvaluator`);
- :mod:`tshc.gym.certificate`: the gym controller file, written, read back and verified;
- :mod:`tshc.gym.config`: the ``[gym]`` and ``[network]`` tables of a ``tshc train`` config;
- :mod:`tshc.gym.train`: the ``tshc train`` run of a ``[gym]`` config (:class:`GymTrainSpec`).
"""

from tshc.gym.certificate import (
    GYM_FORMAT,
    RTOL,
    GymFileError,
    gym_controller_dict,
    gym_problem_from_dict,
    is_gym_controller,
    read_gym_controller,
    verify_gym_dict,
    verify_gym_file,
    write_gym_controller,
)
from tshc.gym.evaluator import GymEvaluator, GymStateEvaluator, default_workers, evaluate_gym
from tshc.gym.plant import GYM_EXTRA, GymnasiumMissingError, GymProblem, GymTask, require_gymnasium
from tshc.gym.success import GymImportRefused, module_source_sha256, resolve_import_path, success_import_path
from tshc.gym.train import GymTrainSpec

__all__ = [
    "GYM_EXTRA",
    "GYM_FORMAT",
    "RTOL",
    "GymEvaluator",
    "GymFileError",
    "GymImportRefused",
    "GymProblem",
    "GymStateEvaluator",
    "GymTask",
    "GymTrainSpec",
    "GymnasiumMissingError",
    "default_workers",
    "evaluate_gym",
    "gym_controller_dict",
    "gym_problem_from_dict",
    "is_gym_controller",
    "module_source_sha256",
    "read_gym_controller",
    "require_gymnasium",
    "resolve_import_path",
    "success_import_path",
    "verify_gym_dict",
    "verify_gym_file",
    "write_gym_controller",
]
