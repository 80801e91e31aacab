"""The tables of a ``tshc train`` config that a Gymnasium plant reads: ``[gym]`` (the env, its tasks, the success
rule, the workers) and ``[network]`` (docs/gym.md, "tshc train with a [gym] config").

:func:`tshc.files.config.parse_config` reads every config; a ``[gym]`` table makes it hand these two tables to
:func:`read_gym_tables` and the run settings to :func:`gym_run_settings`, and it reads ``[tshc]`` and ``[run]``
itself, as for every plant. Errors are :class:`tshc.files.validate.ValidationError` naming the dotted field.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from tshc.files.validate import ValidationError as ConfigError
from tshc.files.validate import int_field, is_int, keys, section
from tshc.gym.plant import MAX_STEPS_RANGE, GymnasiumMissingError, GymProblem, GymTask, require_gymnasium
from tshc.gym.success import GymImportRefused, check_env_id_import, import_allowed, resolve_import_path
from tshc.gym.train import BACKEND, PRECISION
from tshc.problem.networks import NETWORK_KINDS, make_network

#: The top-level tables read here; a ``[gym]`` config has these, ``[tshc]`` and ``[run]``.
TABLES = ("gym", "network")
GYM_KEYS = ("env_id", "env_kwargs", "success", "seeds", "tasks", "max_steps", "workers", "obs_scale", "t_goal")
GYM_TASK_KEYS = ("seed", "options", "max_steps")
GYM_NETWORK_KEYS = ("kind", "layers")


@dataclass(frozen=True)
class GymTables:
    """What the ``[gym]`` and ``[network]`` tables say: the problem, the worker processes and the success
    predicates the user allowed to be imported."""

    problem: GymProblem
    workers: int
    allow_import: tuple[str, ...]


def _success(g: dict, allow_import: bool | str | Iterable[str]) -> str | Callable:
    """``gym.success``: a rule string, or the predicate ``{callable = "module:qualname"}`` imports (only when
    ``allow_import`` names it or is True)."""
    success: Any = g.get("success", "terminated")
    if isinstance(success, dict):
        keys(success, "gym.success", ("callable",))
        path = success.get("callable")
        if not isinstance(path, str) or path.count(":") != 1 or not all(path.split(":")):
            raise ConfigError(f"gym.success.callable: {path!r} must be a string module:qualname")
        if not import_allowed(path, allow_import):
            raise ConfigError(
                f"gym.success.callable: {path!r} would be imported and run; name it on the command line to allow "
                f"it (--allow-import {path})"
            )
        try:
            return resolve_import_path(path)
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"gym.success.callable: {path!r} does not import ({e})") from None
    if not isinstance(success, str):
        raise ConfigError(
            f"gym.success: {success!r} must be 'terminated', 'info:KEY' or a table {{callable = \"module:qualname\"}}"
        )
    named = [allow_import] if isinstance(allow_import, str) else [] if isinstance(allow_import, bool) else allow_import
    if allow_import and allow_import is not True and any(p != g.get("env_id") for p in named):
        raise ConfigError("--allow-import: the config's gym.success is not a callable; nothing to import")
    return success


def _tasks(g: dict) -> list[GymTask]:
    """``gym.seeds`` (one task per reset seed) or ``gym.tasks`` (tables seed, options, max_steps), with the
    default ``gym.max_steps``."""
    max_steps = g.get("max_steps")
    if max_steps is not None:
        max_steps = int_field(g, "max_steps", "gym", 0, *MAX_STEPS_RANGE)
    if ("seeds" in g) == ("tasks" in g):
        raise ConfigError("gym.seeds: give exactly one of gym.seeds = [..] and gym.tasks = [{seed = .., ..}]")
    tasks = []
    if "seeds" in g:
        seeds = g["seeds"]
        if not isinstance(seeds, list) or not seeds:
            raise ConfigError(f"gym.seeds: {seeds!r} must be a non-empty list of integers in [0, 2**63 - 1]")
        for k, s in enumerate(seeds):
            try:
                tasks.append(GymTask(s, None, max_steps))
            except ValueError as e:
                raise ConfigError(f"gym.seeds[{k}]: {e}") from None
        return tasks
    rows = g["tasks"]
    if not isinstance(rows, list) or not rows:
        raise ConfigError("gym.tasks: must be a non-empty list of tables {seed = .., options = {..}, max_steps}")
    for k, row in enumerate(rows):
        where = f"gym.tasks[{k}]"
        if not isinstance(row, dict):
            raise ConfigError(f"{where}: expected a table, got {type(row).__name__}")
        keys(row, where, GYM_TASK_KEYS)
        if "seed" not in row:
            raise ConfigError(f"{where}.seed: missing; an integer in [0, 2**63 - 1]")
        try:
            tasks.append(GymTask(row["seed"], row.get("options"), row.get("max_steps", max_steps)))
        except ValueError as e:
            raise ConfigError(f"{where}.{e}") from None
    return tasks


def read_gym_tables(doc: dict, allow_import: bool | str | Iterable[str] = ()) -> GymTables:
    """Validate the ``[gym]`` and ``[network]`` tables of a config and build its :class:`GymProblem` (this makes
    the env once). A ``success = {callable = "mod:qual"}`` predicate is imported only when ``allow_import`` names
    it (``--allow-import mod:qual``) or is True."""
    try:
        require_gymnasium()
    except GymnasiumMissingError as e:
        raise ConfigError(f"gym: {e}") from None
    g = section(doc, "gym", GYM_KEYS)
    env_id = g.get("env_id")
    if not isinstance(env_id, str) or not env_id:
        raise ConfigError(f"gym.env_id: {env_id!r} must be a non-empty string, a registered Gymnasium id")
    try:
        check_env_id_import(env_id, allow_import, "gym.env_id")
    except GymImportRefused as e:
        raise ConfigError(str(e)) from None
    kwargs = g.get("env_kwargs", {})
    if not isinstance(kwargs, dict):
        raise ConfigError(f"gym.env_kwargs: expected a table, got {type(kwargs).__name__}")
    success = _success(g, allow_import)
    tasks = _tasks(g)
    workers = int_field(g, "workers", "gym", 1, 1, 1024)
    t_goal = int_field(g, "t_goal", "gym", 1, *MAX_STEPS_RANGE)
    obs_scale = g.get("obs_scale")
    if obs_scale is not None and not isinstance(obs_scale, list):
        raise ConfigError(f"gym.obs_scale: {obs_scale!r} must be a list of numbers > 0")
    net_sec = section(doc, "network", GYM_NETWORK_KEYS)
    kind = net_sec.get("kind", "mlp")
    if kind not in NETWORK_KINDS:
        raise ConfigError(f"network.kind: {kind!r} is not one of {', '.join(NETWORK_KINDS)}")
    layers = net_sec.get("layers")
    if layers is None:
        raise ConfigError("network.layers: missing; list the sizes [n_observations, hidden..., n_actions]")
    if not isinstance(layers, list) or not all(is_int(n) and n >= 1 for n in layers):
        raise ConfigError(f"network.layers: {layers!r} must list integer layer sizes, each >= 1")
    try:
        network = make_network(kind, layers)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    try:
        problem = GymProblem(
            env_id=env_id,
            env_kwargs=kwargs,
            tasks=tuple(tasks),
            network=network,
            obs_scale=None if obs_scale is None else tuple(obs_scale),
            success=success,
            t_goal=t_goal,
        )
    except ValueError as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith("network.") else f"gym.{msg}") from None
    if isinstance(allow_import, bool) or not allow_import:
        allowed: tuple[str, ...] = ()
    else:
        allowed = (allow_import,) if isinstance(allow_import, str) else tuple(allow_import)
    return GymTables(problem=problem, workers=workers, allow_import=allowed)


def gym_run_settings(backend: str | None, precision: str | None) -> tuple[str, str]:
    """``(backend, precision)`` of a ``[gym]`` run, always ``gym`` / ``float64``; another value given (``[run]``,
    ``--backend``, ``--precision``) is refused."""
    for name, given, fixed in (("backend", backend, BACKEND), ("precision", precision, PRECISION)):
        if given is not None and given != fixed:
            raise ConfigError(
                f"{name}: {given!r} does not apply to a [gym] config, which always runs {BACKEND}/{PRECISION}; "
                f"leave --{name} out"
            )
    return BACKEND, PRECISION
