"""Configuration loading: shipped values against the paper's tables, and every error path."""

import math
import re

import pytest
import yaml

from flightctl.config import (
    ConfigError,
    load_controller,
    load_vehicle,
    replace_path,
)
from flightctl.scenario import load_scenario

CONTROLLER = {
    "name": "tmp",
    "dt_s": 0.02,
    "horizon": 25,
    "weights": {
        "position": [80, 80, 80],
        "velocity": [2, 2, 2],
        "attitude": [0.01, 0.01, 1.0],
        "angular_rate": [0.01, 0.01, 0.01],
        "input": [1, 1, 1, 1],
    },
    "terminal_weight_factor": 1.0,
    "prox_regularisation": 0.01,
    "param_deviation_max": [0.04, 0.04, 0.02, 0.1],
}


def _write(tmp_path, name, data):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _vehicle_dict():
    from flightctl.config import CONFIG_DIR

    return yaml.safe_load((CONFIG_DIR / "vehicles" / "iris_sim.yaml").read_text())


def _controller_error(tmp_path, mutate) -> str:
    data = yaml.safe_load(yaml.safe_dump(CONTROLLER))
    mutate(data)
    path = _write(tmp_path, "ctrl.yaml", data)
    with pytest.raises(ConfigError) as err:
        load_controller(path)
    msg = str(err.value)
    assert str(path) in msg
    return msg


# -- shipped configs against Tables II-IV ----------------------------------------------------


def test_vehicles_match_table_ii():
    iris = load_vehicle("iris_sim")
    assert (iris.mass_robot_kg, iris.payload_mass_kg) == (1.535, 0.2)
    assert iris.com_offset_m == (0.0, 0.0, 0.0)
    assert iris.inertia_kg_m2 == (0.029, 0.029, 0.055)
    assert iris.thrust_coefficient == 5.86e-6
    assert iris.moment_ratio_m == 0.06
    assert iris.arm_length_m == 0.28
    assert iris.payload_offset_z_m == 0.15
    # u_h = m g / (4 k_f) = 1.735 * 9.81 / (4 * 5.86) per (1e3 rad/s)^2
    assert iris.hover_input == pytest.approx(1.735 * 9.81 / (4 * 5.86), rel=1e-12)
    assert iris.input_max == pytest.approx(1.21)
    assert iris.nominal_params == (0.0, 0.0, 0.0, 0.2)

    mk = load_vehicle("mk_experiment")
    assert (mk.mass_robot_kg, mk.payload_mass_kg) == (1.420, 0.2)
    assert mk.inertia_kg_m2 == (0.022, 0.022, 0.020)
    # Table II gives 5.9e-4 N/Hz^2; per (rad/s)^2 that is divided by (2 pi)^2.
    assert mk.thrust_coefficient == pytest.approx(5.9e-4 / (2 * math.pi) ** 2, rel=1e-4)
    assert mk.moment_ratio_m == 0.017
    assert mk.arm_length_m == 0.23
    assert mk.payload_offset_z_m == 0.15
    assert mk.hover_input < mk.input_max


def test_tracking_controllers_match_table_iii():
    sim = load_controller("tracking_sim")
    assert (sim.dt_s, sim.horizon) == (0.02, 25)
    assert sim.weights.position == (80, 80, 80)
    assert sim.weights.velocity == (2, 2, 2)
    assert sim.weights.attitude == (0.01, 0.01, 1.0)
    assert sim.weights.angular_rate == (0.01,) * 3
    assert sim.weights.input == (1,) * 4
    assert sim.prox_regularisation == 0.01
    assert sim.param_deviation_max == (0.04, 0.04, 0.02, 0.1)
    assert sim.terminal_weight_factor == 1.0  # l_N = l_x in (35)

    exp = load_controller("tracking_experiment")
    assert (exp.dt_s, exp.horizon) == (0.025, 20)
    assert exp.weights.position == (10,) * 3
    assert exp.weights.velocity == (1,) * 3
    assert exp.weights.attitude == (0.1, 0.1, 5.0)
    assert exp.weights.angular_rate == (0.01,) * 3
    assert exp.weights.input == (1,) * 4
    assert exp.prox_regularisation == 0.01
    assert exp.param_deviation_max == (0.03, 0.03, 0.02, 0.05)


def test_aperture_controller_matches_table_iv():
    ap = load_controller("aperture")
    assert ap.dt_s == 0.02
    assert ap.horizon in (25, 35)
    assert ap.weights.position == (1,) * 3
    assert ap.weights.velocity[0] in (0.02, 0.05)
    assert ap.weights.attitude == (0.01,) * 3
    assert ap.weights.angular_rate == (0.01,) * 3
    assert ap.weights.input == (0.5,) * 4
    assert ap.terminal_weight_factor == 10.0  # l_N = 10 l_x in (36)
    assert ap.prox_regularisation == 0.01
    assert ap.param_deviation_max == (0.02, 0.02, 0.01, 0.1)


@pytest.mark.parametrize("name", ["track-A", "track-A-yaw", "track-B", "track-B-yaw",
                                  "aperture"])
def test_builtin_scenarios_load(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.vehicle.name == "iris_sim"
    assert sc.controller.name == ("aperture" if name == "aperture" else "tracking_sim")


# -- error messages ---------------------------------------------------------------------------


def test_unknown_key_names_file_and_key(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.update(horizn=25))
    assert "horizn" in msg and "unknown key" in msg


def test_missing_key(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.pop("dt_s"))
    assert re.search(r"dt_s: missing key", msg)


def test_string_where_a_number_belongs(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.update(dt_s="fast"))
    assert "dt_s" in msg and "a number" in msg and "'fast'" in msg


def test_integer_field_rejects_a_fraction(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.update(horizon=25.5))
    assert "horizon" in msg and "integer" in msg


def test_out_of_range_names_the_range(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.update(horizon=500))
    assert "horizon" in msg and "[2, 200]" in msg and "500" in msg


def test_a_bad_tube_alignment_names_the_key_and_the_choices(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.update(tube_alignment="sideways"))
    assert "tube_alignment" in msg and "time, index" in msg and "'sideways'" in msg


def test_wrong_list_length(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d.update(param_deviation_max=[0.1, 0.1]))
    assert "param_deviation_max" in msg and "length 4" in msg


def test_nested_key_is_dotted(tmp_path):
    msg = _controller_error(tmp_path, lambda d: d["weights"].update(position=[1, 1]))
    assert "weights.position" in msg and "length 3" in msg
    msg = _controller_error(tmp_path, lambda d: d["weights"].update(velocity=[1, -1, 1]))
    assert "weights.velocity" in msg and "[0, 1000000" in msg
    msg = _controller_error(tmp_path, lambda d: d["weights"].update(speed=[1, 1, 1]))
    assert "weights.speed" in msg and "unknown key" in msg
    msg = _controller_error(tmp_path, lambda d: d["weights"].pop("input"))
    assert "weights.input: missing key" in msg


def test_vehicle_errors(tmp_path):
    data = _vehicle_dict()
    data["rotors"][2]["spin"] = "clockwise"
    path = _write(tmp_path, "veh.yaml", data)
    with pytest.raises(ConfigError, match=r"rotors\[2\]\.spin.*ccw, cw"):
        load_vehicle(path)
    data = _vehicle_dict()
    data["mass_robot_kg"] = 5.0  # hover would need more than the maximum rotor speed
    path = _write(tmp_path, "veh.yaml", data)
    with pytest.raises(ConfigError, match="hover needs"):
        load_vehicle(path)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_controller(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("dt_s: [0.02\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_controller(bad)


# -- scenarios outside config/ ----------------------------------------------------------------


SCENARIO = {
    "kind": "tracking",
    "vehicle": "iris_sim",
    "controller": "tracking_sim",
    "start": [0.0, 0.0, 1.0],
    "waypoints": [[0, 0, 1], [1, 0, 1]],
    "speed_m_s": 0.5,
    "duration_s": 2.0,
}


def test_scenario_in_tmp_folder_resolves_config_names(tmp_path):
    path = _write(tmp_path, "mine.yaml", SCENARIO)
    sc = load_scenario(path)
    assert sc.name == "mine"
    assert sc.vehicle == load_vehicle("iris_sim")
    assert sc.controller == load_controller("tracking_sim")
    pos, vel, _ = sc.reference([1.0])
    assert pos[0] == pytest.approx([0.5, 0.0, 1.0])
    assert vel[0] == pytest.approx([0.5, 0.0, 0.0])


def test_scenario_with_relative_controller_path(tmp_path, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    ctrl = dict(CONTROLLER, name="local", horizon=12)
    _write(sub, "local_ctrl.yaml", ctrl)
    path = _write(sub, "mine.yaml", dict(SCENARIO, controller="local_ctrl.yaml"))
    monkeypatch.chdir(tmp_path)  # the path is relative to the scenario, not to the cwd
    sc = load_scenario(path)
    assert sc.controller.name == "local" and sc.controller.horizon == 12
    _write(tmp_path, "up_ctrl.yaml", dict(ctrl, name="up"))
    sc = load_scenario(_write(sub, "mine2.yaml", dict(SCENARIO, controller="../up_ctrl.yaml")))
    assert sc.controller.name == "up"


def test_scenario_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown scenario 'track-Z'.*track-A"):
        load_scenario("track-Z")
    path = _write(tmp_path, "s.yaml", dict(SCENARIO, controller="missing_ctrl.yaml"))
    with pytest.raises(ConfigError, match="missing_ctrl.yaml: file not found"):
        load_scenario(path)
    data = dict(SCENARIO)
    data.pop("waypoints")
    with pytest.raises(ConfigError, match="waypoints"):
        load_scenario(_write(tmp_path, "s.yaml", data))
    with pytest.raises(ConfigError, match=r"s\.yaml: kind"):
        load_scenario(_write(tmp_path, "s.yaml", dict(SCENARIO, kind="race")))


# -- overrides --------------------------------------------------------------------------------


def test_replace_path_overrides():
    base = load_controller("aperture")
    cfg = replace_path(base, "horizon", 35)
    assert cfg.horizon == 35 and base.horizon == 25
    cfg = replace_path(cfg, "weights.velocity", 0.05)
    assert cfg.weights.velocity == (0.05, 0.05, 0.05)
    assert cfg.weights.position == base.weights.position
    cfg = replace_path(cfg, "qp.eps_abs", 1e-11)
    assert cfg.qp.eps_abs == 1e-11 and cfg.qp.max_iter == base.qp.max_iter
    cfg = replace_path(cfg, "param_deviation_max", [0.1, 0.1, 0.1, 0.2])
    assert cfg.param_deviation_max == (0.1, 0.1, 0.1, 0.2)


def test_replace_path_errors():
    base = load_controller("aperture")
    with pytest.raises(ConfigError, match=r"override: horizn: unknown key"):
        replace_path(base, "horizn", 35)
    with pytest.raises(ConfigError, match=r"override: weights\.speed: unknown key"):
        replace_path(base, "weights.speed", 1.0)
    with pytest.raises(ConfigError, match=r"override: horizon: .*\[2, 200\]"):
        replace_path(base, "horizon", 1)
    with pytest.raises(ConfigError, match=r"override: weights\.input.*positive|1e-09"):
        replace_path(base, "weights.input", 0.0)
    with pytest.raises(ConfigError, match=r"override: gains: .*riccati"):
        replace_path(base, "gains", "magic")
    with pytest.raises(ConfigError, match=r"qp\.penalty_escalations: .*integer in \[0, 3\]"):
        replace_path(base, "qp.penalty_escalations", 4)
    assert replace_path(base, "qp.penalty_escalations", 2).qp.penalty_escalations == 2


def test_make_controller_applies_overrides():
    from flightctl import make_controller

    sc = load_scenario("track-A")
    # (keep the horizon: a new horizon compiles a new model library)
    c = make_controller("mpc", sc, **{"weights.velocity": 0.05, "qp.eps_abs": 1e-10})
    assert c.scenario.controller.weights.velocity == (0.05,) * 3
    assert c.rti.solver.qp.settings.eps_abs == 1e-10
    assert sc.controller.weights.velocity == (2, 2, 2)  # the scenario itself is untouched
    with pytest.raises(ConfigError, match="horizn"):
        make_controller("mpc", sc, horizn=12)
