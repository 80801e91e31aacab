"""Online use of a trained controller: one step of features, network, windows and scaling per sampling time.

``Controller.act`` turns a measured state and a goal into the controls to apply (one per channel of the plant),
keeping the actuator memory (and a recurrent controller's state, reset by ``reset``: Alg. 1 step 11) itself, and
latches ``done`` once the goal test holds (then a plant with hold values on its channels holds: the bicycle stands
still until the goal changes); ``Controller.simulate`` drives a stored task closed-loop through ``act`` and the
plant's own step function, which reproduces the engine's trajectory. Any plant works; a plant with a symmetry
(``Plant.mirror``) serves the reflected half of its goals by control mirroring (:mod:`tshc.online.mirror`), and a
plant with a pose (``Plant.pose_states``) serves setpoints through goal tuples (:mod:`tshc.online.setpoints`).
docs/usage.md, "Online use", describes the contract.

Tasks with obstacles (semantics §10, the parking scenarios) are simulated with the collision test: a run stops
with a crash when the footprint touches an obstacle, and reports the smallest footprint-obstacle distance along it
(``min_clearance``). ``Controller.drive_from`` drives from an arbitrary start pose (on the training grid or off it)
to the goal the tasks share, through the task whose start pose is nearest (:func:`tshc.online.poses.start_distance`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tshc.engine import reference as ref
from tshc.files.controller_file import problem_from_dict, read_controller
from tshc.online.mirror import mirror_controls, mirror_obstacles, mirror_state, mirror_workspace, reflected_controls
from tshc.online.poses import HEADING_WEIGHT, check_pose, check_state, nearest_start, obstacles_from, pose_index
from tshc.online.setpoints import Plan, SetpointServing
from tshc.problem import Problem
from tshc.problem.rewards import wrap_angle
from tshc.problem.tasks import Task

#: readers of the other controller documents :meth:`Controller.load` accepts, by their ``format`` field:
#: ``reader(doc, path, check_hash)`` (a partitioned file: :mod:`tshc.online.partitions` adds its reader)
DOCUMENT_READERS: dict[str, Callable[[dict, str, bool], Any]] = {}


def angle_branches(problem: Problem) -> dict[int, tuple[float, float]]:
    """For each angle state of the plant: the half-open range ``(lo, lo + 2 pi]`` goals are wrapped into, (-pi, pi]
    when every task's goal angle lies in it, else the range centred on the tasks' goal angles."""
    out = {}
    for i in problem.plant.angle_index():
        vals = [float(t.goal[i]) for t in problem.tasks]
        if all(-math.pi < v <= math.pi for v in vals):
            out[i] = (-math.pi, math.pi)
        else:
            c = 0.5 * (min(vals) + max(vals))
            out[i] = (c - math.pi, c + math.pi)
    return out


class Controller(SetpointServing):
    """A trained controller: ``reset(start)``, then ``act(state, goal)`` once per sampling time ``ts``."""

    def __init__(self, problem: Problem, theta: np.ndarray, goal_tuples: Sequence[dict] = ()) -> None:
        self.problem = problem
        self.theta = np.asarray(theta, dtype=np.float64).copy()
        if self.theta.shape != (problem.n_params,):
            raise ValueError(f"theta: needs {problem.n_params} entries, got shape {list(self.theta.shape)}")
        self.goal_tuples: list[dict[str, Any]] = [
            {
                "task": g.get("task"),
                "intended": np.array(g["intended"], dtype=np.float64),
                "reached": np.array(g["reached"], dtype=np.float64),
            }
            for g in goal_tuples
        ]
        self.ctx = ref.plant_context(problem)
        self.plant = self.ctx["plant"]
        nc = self.plant.n_control
        self.u_prev = [0.0] * nc  # the last applied controls (network frame)
        self.a_prev = [0.0] * nc  # the last raw network outputs
        self.mirror = False
        self.net_state = problem.network.initial_state()
        self.gear: int | None = None  # the gear the last act selected (None: no gear channel)
        self._setpoint: tuple[float, ...] | None = None
        self._goal: np.ndarray | None = None
        self._ready = False
        self.last_plan: Plan | None = None
        tasks = problem.tasks
        #: the goal test of ``done``: every tolerance the tightest of the tasks', t_goal the largest
        self.done_tolerance = {k: min(t.tolerance[k] for t in tasks) for k in self.plant.tolerance_keys}
        self.done_t_goal = max(t.t_goal for t in tasks)
        #: whether the controller holds once ``done`` (a channel with a hold value, :class:`tshc.plants.Channel`)
        self.holds = any(c.hold is not None for c in self.plant.controls)
        self.done = False
        self._run = 0
        self._acted = False
        self._done_goal: tuple[float, ...] | None = None
        self._branch = angle_branches(problem)

    @classmethod
    def from_dict(cls, doc: dict) -> Controller:
        """From a controller document (docs/format.md)."""
        problem, theta = problem_from_dict(doc)
        return cls(problem, theta, doc.get("goal_tuples") or ())

    @classmethod
    def load(cls, path: str | os.PathLike, check_hash: bool = True) -> Any:
        """From a controller file (semantics §8). A partitioned file (``tshc-partition/1``) gives a
        :class:`tshc.online.PartitionedController`, which has this online interface with a dispatcher.

        A file whose theta or claims differ from its recorded sha256 hashes (an edited file) raises
        :class:`tshc.files.controller_file.IntegrityError` unless ``check_hash`` is false (docs/format.md)."""
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        reader = DOCUMENT_READERS.get(str(doc.get("format"))) if isinstance(doc, dict) else None
        if reader is not None:
            return reader(doc, str(path), check_hash)
        return cls.from_dict(read_controller(path, check_hash=check_hash))  # the controller file's checks, messages

    @property
    def ts(self) -> float:
        """Sampling time: call ``act`` once every ``ts`` seconds."""
        return self.problem.model.ts

    def reset(self, start_state: Sequence[float], mirror: bool = False) -> None:
        """Start an episode: previous controls 0 (a channel that sets a state: that state's start value), previous
        network outputs 0, a recurrent network's state zero (Alg. 1 step 11).

        ``mirror`` (a plant with ``Plant.mirror``) serves the episode by control mirroring (paper Sect. IV-C):
        ``act`` reflects state and goal (the bicycle: y -> -y, psi -> -psi) before the network and negates the
        controls the symmetry names (the steering) after it.
        """
        if mirror:
            reflected_controls(self.plant)  # ValueError for a plant without a symmetry
        start_state = check_state(start_state, self.plant, "start_state")
        nc = self.plant.n_control
        self.u_prev = [
            float(start_state[self.plant.states.index(c.prev_state)]) if c.prev_state is not None else 0.0
            for c in self.plant.controls
        ]
        self.a_prev = [0.0] * nc
        self.net_state = self.problem.network.initial_state()
        self.mirror = bool(mirror)
        self._setpoint = None
        self._goal = None
        self._ready = True
        self.last_plan = None
        self.done, self._run, self._acted, self._done_goal = False, 0, False, None

    def act(self, state: Sequence[float] | np.ndarray, goal: Sequence[float] | np.ndarray) -> np.ndarray:
        """The controls to apply (one per channel, e.g. ``[v_t, delta_t]``) for a measured ``state`` and ``goal``.

        Features use the measured state and the goal with each angle of the plant (the bicycle's heading) wrapped
        into the range of the tasks' goals ((-pi, pi] when they lie in it), so 270 deg and -90 deg are the same
        goal; the window of a channel that sets a state (the bicycle's speed) uses the actuator memory (the last
        commanded value), which equals the state in simulation. The memory (and a recurrent network's state) then
        advances. In a mirrored episode the memory lives in the network's (reflected) frame; a recurrent state is
        carried unchanged across a mirror switch in :meth:`act_setpoint`.

        ``done``: from the second call after ``reset`` on (the goal test applies to states a step produced, eq. 2),
        each call checks the measured state against the goal with :attr:`done_tolerance`; after
        :attr:`done_t_goal` consecutive hits ``done`` latches until ``reset`` or a different goal. While it is set,
        a plant with hold values (:attr:`holds`; the bicycle) holds (:meth:`hold`): each channel with a hold value
        applies it (the bicycle's speed 0), the others keep their last value, the network is not run. Other
        plants keep acting; their caller reads ``done``.
        """
        if not self._ready:
            raise RuntimeError("Controller.act: call reset(start_state) first")
        state, goal = check_state(state, self.plant, "state"), check_state(goal, self.plant, "goal")
        key = tuple(goal)
        if key != self._done_goal:
            self.done, self._run, self._done_goal = False, 0, key
        if self.mirror:
            state, goal = mirror_state(self.plant, state), mirror_state(self.plant, goal)
        goal = self.wrap_goal(goal)
        ctx, plant = self.ctx, self.plant
        if self._acted and not self.done:
            self._run = self._run + 1 if ref.goal_flag(ctx, state, goal, self.done_tolerance) else 0
            self.done = self._run >= self.done_t_goal
        self._acted = True
        if self.done and self.holds:
            u = self.hold()
        else:
            s = ref.features(ctx, state, goal, self.a_prev)  # step 1
            u_raw, self.net_state = self.network_step(s, self.net_state)  # step 2
            z_mem = [float(c) for c in state]
            for k, c in enumerate(plant.controls):
                if c.prev_state is not None:
                    z_mem[plant.states.index(c.prev_state)] = self.u_prev[k]
            self.gear = ref.gear_of(ctx, u_raw) if ctx["gear_ch"] is not None else None
            u = ref.apply(ctx, z_mem, goal, self.u_prev, u_raw)  # steps 3-4
            self.u_prev = list(u)
            self.a_prev = [float(a) for a in u_raw[: plant.n_control]]
        return np.array(mirror_controls(plant, u) if self.mirror else u, dtype=np.float64)

    def network_step(self, s: Any, state: Any) -> tuple[np.ndarray, Any]:
        """The network on feature vector ``s`` from recurrent state ``state``: ``(outputs, new state)``
        (``problem.network.step``; :class:`tshc.export.onnx.OnnxController` runs an exported graph instead)."""
        return self.problem.network.step(self.theta, s, state)

    def hold(self) -> tuple[float, ...]:
        """What a done controller applies (network frame): each channel's hold value, the others' last value.

        The bicycle's step to speed 0 is outside the speed channel's rate window (the kinematic model's speed is
        the commanded one); the goal test bounds the speed it stops from by the speed tolerance (a real vehicle
        braking at ``dv_min`` rolls ``v^2 / (2 |dv_min|)`` further: 0.24 m from 5 km/h at 4 m/s^2)."""
        chans = zip(self.plant.controls, self.u_prev, strict=True)
        self.u_prev = [float(c.hold) if c.hold is not None else u for c, u in chans]
        return tuple(self.u_prev)

    def wrap_goal(self, goal: Sequence[float] | np.ndarray) -> list[float]:
        """``goal`` with every angle of the plant moved by whole turns into its branch (:func:`angle_branches`);
        a goal already inside is returned unchanged, bit for bit."""
        g = [float(c) for c in goal]
        for i, (lo, hi) in self._branch.items():
            if not (lo < g[i] <= hi):
                g[i] = lo + math.pi + wrap_angle(g[i] - lo - math.pi)
        return g

    def simulate(self, task_index: int, mirror: bool = False) -> dict:
        """Run stored task ``task_index`` closed-loop through ``act`` and the plant (semantics §2).

        With ``mirror`` the task's start and goal are reflected and the episode is served by mirroring; its
        trajectory is the reflection of the unmirrored one (obstacles reflected too). Returns
        :meth:`closed_loop`'s ``solved``, ``steps``, ``path_length``, ``final_state``, ``crashed``, ``collision``,
        ``min_clearance`` (the certificate's ``clearance``), ``states`` [steps+1, n_state] and ``controls``
        [steps, n_control].
        """
        task = self.problem.tasks[task_index]
        start: Sequence[float] = task.start
        goal: Sequence[float] = task.goal
        if mirror:
            start, goal = mirror_state(self.plant, start), mirror_state(self.plant, goal)
        return self.closed_loop(start, goal, task, mirror, task.t_max)

    def closed_loop(
        self,
        start: Sequence[float],
        goal: Sequence[float] | np.ndarray,
        task: Task,
        mirror: bool,
        t_max: int,
        obstacles: Sequence | None = None,
    ) -> dict:
        """Run ``act`` and the plant from ``start`` towards ``goal`` with ``task``'s tolerances, ``t_goal`` and
        workspace (reflected when ``mirror``), the steps of semantics §2 in the engine's order.

        Obstacles (semantics §10): ``task``'s own (reflected when ``mirror``), or ``obstacles`` when given (in
        the real frame; an empty list: none). The run stops with a crash when the footprint touches one on a step
        (the kernel's swept test) or leaves the workspace, and with ``solved`` when the goal test held for
        ``t_goal`` consecutive steps. Besides ``solved``, ``steps``, ``path_length``, ``final_state``, ``states``
        and ``controls`` it reports ``crashed``, ``collision`` (the crash was the footprint touching an obstacle)
        and ``min_clearance``: the smallest footprint-obstacle distance over every state of the run, the start
        included (the certificate's ``clearance``; ``None`` without obstacles)."""
        z = tuple(float(c) for c in start)
        goal = tuple(float(c) for c in goal)
        self.reset(z, mirror=mirror)
        ctx, plant = self.ctx, self.plant
        run, P, solved, steps = 0, 0.0, False, 0
        crashed = collision = False
        states, controls = [z], []
        ws = mirror_workspace(plant, task.workspace) if mirror else task.workspace
        if obstacles is None:
            obs = tuple(task.obstacles)
            if mirror and obs:
                obs = mirror_obstacles(plant, obs)
        else:
            obs = obstacles_from(obstacles)
        obst = self._obstacle_context(obs)
        for _t in range(t_max):
            u = tuple(float(c) for c in self.act(z, goal))
            zn = tuple(float(c) for c in plant.step(z, u, ctx["p"], ctx["ts"]))
            if plant.path is not None:
                P += float(plant.path(z, u, zn, ctx["p"], ctx["ts"]))
            crashed = ref.crashed(ctx, zn, ws)  # non-finite, out of the workspace, the plant's crash hook
            if not crashed and obst is not None:
                collision = crashed = ref.hits_obstacle(obst, z, zn)
            z = zn
            steps += 1
            states.append(z)
            controls.append(u)
            if crashed:
                break
            run = run + 1 if ref.goal_flag(ctx, z, goal, task.tolerance) else 0
            if run >= task.t_goal:
                solved = True
                break
        arr = np.array(states)
        clearance = None
        if obst is not None:
            from tshc.problem.geometry import pack_obstacles, trajectory_clearance

            ix, iy, ip = obst[0]
            packed = pack_obstacles([obs])
            clearance = trajectory_clearance(arr[:, [ix, iy, ip]], 0, packed, obst[1][4])
        return {
            "solved": solved,
            "steps": steps,
            "path_length": P,
            "final_state": list(z),
            "crashed": crashed,
            "collision": collision,
            "min_clearance": clearance,
            "states": arr,
            "controls": np.array(controls),
        }

    def _obstacle_context(self, obstacles: Sequence) -> tuple | None:
        """What :func:`tshc.engine.reference.hits_obstacle` reads for these obstacles (``None``: no obstacles)."""
        if not obstacles:
            return None
        if self.plant.pose_states is None:
            raise ValueError(f"obstacles: {self.plant.name} has no footprint (pose_states); leave them out")
        from tshc.problem import geometry

        ov, on, oc, npo = geometry.pack_obstacles([obstacles])
        pose = pose_index(self.plant, "obstacles")
        return pose, (ov, on, oc, npo, geometry.body_array(self.problem.model), np.zeros((4, 2)))

    # ------------------------------------------------------------------------------------ start poses
    def task_starts(self) -> list[tuple[float, float, float]]:
        """The start pose ``(x, y, psi)`` of every task (the training grid of a parking controller)."""
        ix, iy, ip = pose_index(self.plant)
        return [(float(t.start[ix]), float(t.start[iy]), float(t.start[ip])) for t in self.problem.tasks]

    def nearest_task(self, start: Sequence[float], heading_weight: float = HEADING_WEIGHT) -> tuple[int, float]:
        """``(task, distance)``: the task whose start pose is nearest to ``start``
        (:func:`tshc.online.poses.start_distance`, ties to the first task)."""
        ix, iy, ip = pose_index(self.plant)
        return nearest_start(self.task_starts(), (start[ix], start[iy], start[ip]), heading_weight)

    @property
    def shared_goal(self) -> tuple[float, ...] | None:
        """The goal every task shares (a parking controller's parked pose), ``None`` when the goals differ."""
        goals = {tuple(float(c) for c in t.goal) for t in self.problem.tasks}
        return next(iter(goals)) if len(goals) == 1 else None

    def drive_from(
        self,
        start: Sequence[float],
        goal: Sequence[float] | None = None,
        t_max: int | None = None,
        obstacles: Sequence | None = None,
        heading_weight: float = HEADING_WEIGHT,
    ) -> dict:
        """Drive from an arbitrary ``start`` pose (the 3 pose numbers, the other states 0, or every state) to
        ``goal`` (default: the goal every task shares, :attr:`shared_goal`) in simulation, with the collision test.

        The task whose start pose is nearest to ``start`` (:meth:`nearest_task`) gives the tolerances,
        ``t_goal``, ``t_max`` (unless given), the workspace and the obstacles (unless ``obstacles`` is given, in
        the real frame). Returns :meth:`closed_loop`'s ``steps``, ``path_length``, ``final_state``, ``crashed``,
        ``collision``, ``min_clearance``, ``states``, ``controls``, and ``parked`` (the exact goal test: every
        tolerance held for ``t_goal`` consecutive steps, the certificate's ``solved``), ``task`` (the nearest
        training task), ``start_distance`` (its distance from ``start``; 0 on the grid), ``start`` and ``goal``.
        """
        z = check_pose(start, self.plant, "start")
        if goal is None:
            g = self.shared_goal
            if g is None:
                raise ValueError("goal: the tasks of this controller have different goals; give the goal to drive to")
        else:
            g = check_pose(goal, self.plant, "goal")
        k, dist = self.nearest_task(z, heading_weight)
        task = self.problem.tasks[k]
        if t_max is not None and not (isinstance(t_max, (int, np.integer)) and t_max >= 1):
            raise ValueError(f"t_max: {t_max!r} must be an integer >= 1 (steps)")
        obs = tuple(task.obstacles) if obstacles is None else obstacles_from(obstacles)
        if obs:  # semantics §10: a start whose footprint touches an obstacle is refused, as in training
            from tshc.problem.geometry import touching

            ix, iy, ip = pose_index(self.plant, "start")
            i = touching(self.problem.model, obs, z[ix], z[iy], z[ip])
            if i is not None:
                name = f" ({obs[i].name})" if obs[i].name else ""
                raise ValueError(
                    f"start: the footprint at the start pose ({z[ix]}, {z[iy]}, {z[ip]}) touches obstacles[{i}]{name}"
                )
        out = self.closed_loop(z, g, task, False, task.t_max if t_max is None else int(t_max), obs)
        out["parked"] = out["solved"]
        out.update({"task": k, "start_distance": dist, "start": list(z), "goal": list(g)})
        return out
