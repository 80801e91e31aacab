"""A user's car model (tests/plants/user_car.py: the bicycle's equations under another name) gets setpoints, control
mirroring, holding once done and routes from what it declares (pose states, ``Plant.mirror``, ``Channel.hold``,
``Plant.errors``), with the built-in bicycle's trajectory bits; a plant that declares none of them is refused by
name of the missing capability."""

from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from tshc.files.controller_file import controller_dict
from tshc.online import Controller, mirror_obstacles, mirror_state
from tshc.online.route import Leg, Route, run_route
from tshc.plants import get_plant, load_plant_ref
from tshc.problem.geometry import Obstacle
from tshc.problem.tasks import DEG
from tshc.search.partition import partition_doc

CAR_FILE = Path(__file__).resolve().parent / "plants" / "user_car.py"


@pytest.fixture(scope="module")
def bike(turns_doc) -> Controller:
    """The session's bicycle controller of turns by 0, 30, 60 and 90 deg (conftest.turns_doc)."""
    return Controller.from_dict(copy.deepcopy(turns_doc))


@pytest.fixture(scope="module")
def car(bike, turns_doc) -> Controller:
    """The same tasks, network and theta on the user's car model (its own parameter record, same values)."""
    plant = load_plant_ref(f"{CAR_FILE}:PLANT")
    params = plant.params(**{f.name: getattr(bike.problem.model, f.name) for f in dataclasses.fields(plant.params)})
    problem = dataclasses.replace(bike.problem, model=params, model_name=plant.name)
    return Controller(problem, bike.theta, copy.deepcopy(turns_doc["goal_tuples"]))


def test_the_user_car_declares_what_the_online_path_reads(car) -> None:
    assert car.plant.name == "user_car" and not car.plant.builtin
    assert car.plant.pose_states == ("x", "y", "psi") and car.plant.mirror is not None and car.holds


def test_a_setpoint_in_the_mirrored_half_is_planned_and_driven_like_the_bicycle(bike, car) -> None:
    sp = [0.4, -0.3, -60.0 * DEG, 0.0]  # 300 deg: the reflected half
    pb, pc = bike.plan(sp), car.plan(sp)
    assert pc.mirror and pb.mirror
    assert (pc.task, pc.certified, pc.substituted) == (pb.task, pb.certified, pb.substituted)
    assert pc.goal.tolist() == pb.goal.tolist() and pc.reached.tolist() == pb.reached.tolist()
    assert pc.error == pb.error and pc.normalised == pb.normalised
    db, dc = bike.drive(sp), car.drive(sp)
    assert dc["mirror"] and dc["steps"] == db["steps"] > 10
    assert np.array_equal(dc["states"], db["states"]) and np.array_equal(dc["controls"], db["controls"])
    assert dc["final_state"][2] < -50.0 * DEG  # it turned the mirrored way, to about -60 deg
    assert (dc["goal_reached"], dc["solved"], dc["error"], dc["path_length"]) == (
        db["goal_reached"],
        db["solved"],
        db["error"],
        db["path_length"],
    )


def test_done_holds_the_user_car_still_like_the_bicycle(bike, car) -> None:
    """Past the goal of the mirrored 60 deg turn, both hold: speed 0, steering held, the same bits every step."""
    goal = mirror_state(car.plant, car.problem.tasks[2].goal)
    runs = []
    for ctl in (bike, car):
        z = (0.0, 0.0, 0.0, 0.0)
        ctl.reset(z, mirror=True)
        out = []
        for _ in range(2500):
            u = tuple(float(c) for c in ctl.act(z, goal))
            z = tuple(float(c) for c in ctl.plant.step(z, u, ctl.ctx["p"], ctl.ts))
            out.append((*z, *u, ctl.done))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])
    done = runs[1][:, 6].astype(bool)
    assert done.any() and done[-1]
    first = int(np.argmax(done))
    assert np.all(runs[1][first + 1 :, 4] == 0.0)  # speed 0 once done
    assert np.all(runs[1][first + 1 :, 5] == runs[1][first + 1, 5])  # the steering held


def test_a_route_drives_the_user_car_like_the_bicycle(bike, car) -> None:
    route = Route(legs=(Leg((0.0, 0.0, 60.0 * DEG, 0.0)), Leg((0.0, 0.0, -30.0 * DEG, 0.0))))
    rb, rc = run_route(bike, route), run_route(car, route)
    assert [leg["mirror"] for leg in rc["legs"]] == [False, True]
    assert np.array_equal(rc["states"], rb["states"]) and np.array_equal(rc["controls"], rb["controls"])
    assert [leg["error"] for leg in rc["legs"]] == [leg["error"] for leg in rb["legs"]]


def test_obstacles_are_reflected_with_the_pose_states(car) -> None:
    """y -> -y for both plants (their symmetry negates y, not x); the ring keeps its orientation (reversed)."""
    tri = Obstacle(parts=(((0.0, 1.0), (2.0, 1.0), (1.0, 3.0)),), name="t")
    want = Obstacle(parts=(((1.0, -3.0), (2.0, -1.0), (0.0, -1.0)),), name="t")
    assert mirror_obstacles(car.plant, [tri]) == (want,)
    assert mirror_obstacles(get_plant("kinematic_bicycle"), [tri]) == (want,)


def test_a_partition_of_user_car_members_is_checked_by_capability(car) -> None:
    doc = controller_dict(car.problem, car.theta)
    pdoc = partition_doc([doc, doc], car.problem)
    from tshc.online import PartitionedController

    pc = PartitionedController(pdoc)
    goal, mirror, member = pc.plan([0.0, 0.0, -30.0 * DEG, 0.0])
    assert mirror and member == 0 and goal[2] == pytest.approx(-30.0 * DEG, abs=0.05)


def test_a_plant_without_a_pose_or_a_symmetry_is_refused_by_capability() -> None:
    from tshc.gym.envs import swing_up_problem

    problem = swing_up_problem(layers=(5, 4, 1))
    ctl = Controller(problem, np.zeros(problem.n_params))
    with pytest.raises(ValueError, match=r"mirror: cartpole declares no symmetry \(Plant.mirror\)"):
        ctl.reset((0.0, 0.0, math.pi, 0.0), mirror=True)
    with pytest.raises(ValueError, match=r"plan: cartpole has no pose states \(Plant.pose_states"):
        ctl.plan((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="route: cartpole has no pose states"):
        run_route(ctl, Route(legs=(Leg((0.0, 0.0, 0.0, 0.0)),)))
    assert not ctl.holds  # the cart-pole keeps acting once done
