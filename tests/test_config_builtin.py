"""The built-in configuration: found from any folder, listed, shown, copied and flown."""

from __future__ import annotations

import pytest

from flightctl import load_scenario
from flightctl.cli import main
from flightctl.config import CONFIG_DIR, ConfigError, builtin_names, builtin_path
from flightctl.service.config import load_service_config


def test_builtin_names_are_exactly_the_files_that_load():
    names = builtin_names("scenarios")
    assert "track-A" in names and "aperture" in names
    for name in names:
        assert load_scenario(name).name == name


def test_unknown_scenario_lists_only_loadable_names():
    with pytest.raises(ConfigError) as err:
        load_scenario("track-Z")
    listed = str(err.value).split("built in: ")[1].split(";")[0].split(", ")
    assert listed == builtin_names("scenarios")
    assert all((CONFIG_DIR / "scenarios" / f"{n}.yaml").is_file() for n in listed)


def test_config_paths_resolve_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert builtin_path("config/vehicles/iris_sim.yaml") == CONFIG_DIR / "vehicles/iris_sim.yaml"
    assert builtin_path("iris_sim", "vehicles") == CONFIG_DIR / "vehicles/iris_sim.yaml"
    assert builtin_path("nope", "vehicles") is None
    assert load_service_config("config/flightctl_experiment.yaml").rate_hz == 100.0
    assert load_service_config("flightctl").scenario == "track-A"
    assert load_scenario("config/scenarios/track-B.yaml").name == "track-B"


def test_config_list_show_copy(tmp_path, capsys, monkeypatch):
    assert main(["config", "list"]) == 0
    out = capsys.readouterr().out
    assert str(CONFIG_DIR) in out
    for folder in ("vehicles", "controllers", "scenarios", ""):
        for name in builtin_names(folder):
            assert f"  {name}" in out
    assert main(["config", "show", "iris_sim"]) == 0
    shown = capsys.readouterr().out
    assert shown.split("\n", 1)[1] == (CONFIG_DIR / "vehicles/iris_sim.yaml").read_text()
    assert main(["config", "copy", "aperture", str(tmp_path / "mine")]) == 2  # ambiguous
    assert "ambiguous" in capsys.readouterr().err
    assert main(["config", "copy", "scenarios/aperture", str(tmp_path / "mine")]) == 0
    copied = tmp_path / "mine" / "aperture.yaml"
    assert copied.read_text() == (CONFIG_DIR / "scenarios/aperture.yaml").read_text()
    assert main(["config", "copy", "scenarios/aperture", str(tmp_path / "mine")]) == 2
    assert "--force" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)        # the copy names its vehicle and controller: built in
    s = load_scenario(str(copied))
    assert s.vehicle.name == "iris_sim" and s.kind == "aperture"
