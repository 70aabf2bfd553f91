"""One robot: the shipped nets and the energy calibration were made from the robot that ``models/m4.xml`` describes
today. A change to the MJCF's ground physics fails here until the labels and nets are remade (or, for the energy
file, until ``m4jax calibrate --replace-shipped`` runs again)."""

import json

import numpy as np
import pytest

from m4jax import robot
from m4jax._paths import data_dir
from m4jax.loop.calibrate import mjcf_sha256
from m4jax.planning.calibrated import ENERGY_FILE
from m4jax.traversability.weights import read_safetensors

NETS = sorted((data_dir("models")).glob("traversability_*.safetensors"))
TODAY = robot.ground_physics_sha256()


@pytest.mark.parametrize("path", NETS, ids=[p.name for p in NETS])
def test_every_shipped_net_names_todays_ground_robot(path):
    header, _ = read_safetensors(path, "weights")
    assert "ground_physics_sha256" in header, f"{path.name} does not say which robot labelled it"
    assert json.loads(header["ground_physics_sha256"]) == TODAY, f"{path.name} was labelled with another robot"


def test_energy_calibration_names_todays_mjcf():
    assert json.loads(ENERGY_FILE.read_text())["mjcf_sha256"] == mjcf_sha256()


def test_the_digest_sees_a_physics_change_and_ignores_flight_only_details():
    s = robot.spec()
    next(j for j in s.joints if j.name == "wheel_fl").damping = np.array([0.002, 0.0, 0.0])
    assert robot.ground_physics_sha256(s.compile()) != TODAY
    s = robot.spec()
    next(a for a in s.actuators if a.name == "thrust_fl").gear = np.array([0, 0, 1, 0, 0, 0.03])
    robot.set_terrain(s, 8, 8, (1.0, 1.0, 1.0, 0.1))
    assert robot.ground_physics_sha256(s.compile()) == TODAY

