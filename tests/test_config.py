"""Run config: defaults, types, key-path errors, --set overrides, path resolution, round trip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from hoitrack_cli.core.errors import ConfigError, InputError
from hoitrack_cli.io.config import (
    InitConfig,
    RunConfig,
    ViewsConfig,
    config_to_dict,
    config_to_yaml,
    from_dict,
    load_config,
)


def write_yaml(path: Path, data: object) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture
def cfg_path(tmp_path: Path) -> Path:
    return write_yaml(tmp_path / "configs" / "walk.yaml", {"capture": "../data/walk"})


def test_defaults_match_the_paper(cfg_path: Path) -> None:
    cfg = load_config(cfg_path)
    assert cfg.views == ViewsConfig(object=None, human="cam0", heldout="auto")
    assert (cfg.frames.start, cfg.frames.stop) == (0, None)
    assert (cfg.object.particles, cfg.object.layers) == (500, 10)
    assert (cfg.human.particles, cfg.human.layers, cfg.human.object_context) == (100, 10, True)
    assert (cfg.contact.p_letgo, cfg.contact.threshold_mm, cfg.contact.slide_sigma_mm) == (0.01, 100.0, 10.0)
    # Depth flips (not in the paper) default on, with the tracker's constants.
    from hoitrack_cli.tracking.contact import FLIP_PROBABILITY, FLIP_WITHIN_MM

    assert (cfg.contact.flip_probability, cfg.contact.flip_within_mm) == (FLIP_PROBABILITY, FLIP_WITHIN_MM)
    assert cfg.init == InitConfig(pose="groundtruth", bootstrap=None, joints=None)
    assert cfg.output is None and cfg.seed == 0


def test_configs_are_frozen(cfg_path: Path) -> None:
    cfg = load_config(cfg_path)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.human.particles = 3  # type: ignore[misc]
    assert isinstance(cfg.views.human_views, tuple)


def test_nested_types_are_converted(tmp_path: Path) -> None:
    path = write_yaml(
        tmp_path / "run.yaml",
        {
            "capture": "cap",
            "views": {"object": ["cam0", "cam1"], "human": ["cam0", "cam2"], "heldout": ["cam3"]},
            "contact": {"threshold_mm": 80, "slide_sigma_mm": 5},  # ints for float fields
            "frames": {"start": 2, "stop": 20},
            "init": {"bootstrap": {"particles": 300}},
            "seed": 7,
        },
    )
    cfg = load_config(path)
    assert cfg.views.object == ("cam0", "cam1")
    assert cfg.views.human_views == ("cam0", "cam2")
    assert cfg.views.heldout == ("cam3",)
    assert isinstance(cfg.contact.threshold_mm, float) and cfg.contact.threshold_mm == 80.0
    assert (cfg.frames.start, cfg.frames.stop) == (2, 20)
    # bootstrap given: pose takes no default, bootstrap's own defaults fill in
    assert cfg.init.pose is None
    assert (cfg.init.bootstrap.particles, cfg.init.bootstrap.layers) == (300, 10)
    assert cfg.seed == 7


def test_human_all_and_heldout_none_load_and_round_trip(tmp_path: Path) -> None:
    path = write_yaml(tmp_path / "run.yaml", {"capture": "cap", "views": {"human": "all", "heldout": "none"}})
    cfg = load_config(path)
    assert cfg.views.human == "all" and cfg.views.heldout == "none"  # resolved against the capture later
    again = write_yaml(tmp_path / "again.yaml", yaml.safe_load(config_to_yaml(cfg)))
    assert load_config(again).views == cfg.views


def test_shipped_rig_configs_track_every_view_or_hold_four_out() -> None:
    configs = Path(__file__).resolve().parents[1] / "configs"
    for name in ("walk_stick", "grasp", "stick_trick"):
        rig, rig4 = load_config(configs / f"{name}_rig.yaml"), load_config(configs / f"{name}_rig4.yaml")
        assert (rig.views.human, rig.views.heldout) == ("all", "none")
        assert (rig4.views.human, rig4.views.heldout) == (("cam0", "cam2", "cam4", "cam6"), "auto")
        paper = load_config(configs / f"{name}.yaml")
        assert (paper.views.human, paper.views.heldout) == ("cam0", "auto")  # the paper's configs unchanged
        for cfg in (rig, rig4):  # everything but the views and the human search as in the paper's config
            assert dataclasses.replace(cfg, views=paper.views, output=paper.output, compare=paper.compare,
                                       human=paper.human) == paper
            assert cfg.init.shape is None  # init.shape is opt-in: the motion suite found it worse (README)
        refined = dataclasses.replace(paper.human, refine=dataclasses.replace(paper.human.refine, steps=5))
        assert rig.human == refined  # the README's "Many views" measures these choices
        assert rig4.human == dataclasses.replace(refined, search="partitioned")


def test_empty_object_views_means_no_object(tmp_path: Path) -> None:
    cfg = load_config(write_yaml(tmp_path / "r.yaml", {"capture": "c", "views": {"object": []}}))
    assert cfg.views.object == ()


def test_unknown_key_names_the_path_and_suggests(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "human": {"particle": 200}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    message = str(info.value)
    assert f"{cfg_path}: human.particle: unknown key" in message
    assert "did you mean 'particles'" in message


def test_unknown_top_level_section(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "contakt": {}})
    with pytest.raises(ConfigError, match=r"contakt: unknown key \(did you mean 'contact'\?\)"):
        load_config(cfg_path)


def test_wrong_type_names_the_path(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "human": {"particles": "many"}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    assert str(info.value) == f"{cfg_path}: human.particles: expected an integer, got 'many'"
    assert isinstance(info.value, InputError)  # CLI exit code 2


@pytest.mark.parametrize(
    "section, message",
    [
        ({"human": {"particles": True}}, "human.particles: expected an integer, got true"),
        ({"human": {"particles": 2.5}}, "human.particles: expected an integer, got 2.5"),
        ({"human": {"object_context": "yes"}}, "human.object_context: expected true or false, got 'yes'"),
        ({"contact": {"p_letgo": "0.1"}}, "contact.p_letgo: expected a number, got '0.1'"),
        ({"views": {"human": ["cam0", 3]}}, "views.human[1]: expected a string, got 3"),
        ({"views": {"heldout": "all"}}, "views.heldout: expected 'auto' or 'none' or a list of strings, got 'all'"),
        ({"views": {"heldout": []}}, "views: heldout: an empty list holds no view out; write heldout: none"),
        ({"views": {"human": "all", "heldout": ["cam1"]}},
         "views: heldout: human: all tracks every view, so none is left to hold out; write heldout: none"),
        ({"views": {"human": ["cam0", "all"]}}, "views: human: 'all' means every view; give it alone"),
        ({"init": {"pose": 5}}, "init.pose: expected 'groundtruth' or a path or null, got 5"),
        ({"frames": {"stop": 0}}, "frames: stop: must be greater than start (0), got 0"),
        ({"contact": {"p_letgo": 1.5}}, "contact: p_letgo: must be in [0, 1], got 1.5"),
        ({"contact": {"flip_probability": -0.1}}, "contact: flip_probability: must be in [0, 1], got -0.1"),
        ({"contact": {"flip_within_mm": 0}}, "contact: flip_within_mm: must be > 0, got 0"),
        ({"human": {"layers": 0}}, "human: layers: must be >= 1, got 0"),
        ({"views": {"heldout": ["cam0"]}}, "views: heldout: cam0 also tracked as human view(s)"),
        ({"init": {"pose": "groundtruth", "joints": "j.csv"}}, "init: give only one of pose, bootstrap, joints"),
        ({"human": [1, 2]}, "human: expected a mapping of HumanConfig keys, got a list"),
    ],
)
def test_invalid_values_are_reported_with_their_path(cfg_path: Path, section: dict, message: str) -> None:
    write_yaml(cfg_path, {"capture": "c", **section})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    assert f"{cfg_path}: {message}" in str(info.value)


def test_bools_are_not_ints_but_ints_are_floats() -> None:
    cfg = from_dict(RunConfig, {"capture": "c", "contact": {"threshold_mm": 7}, "seed": 3})
    assert cfg.contact.threshold_mm == 7.0 and type(cfg.contact.threshold_mm) is float
    with pytest.raises(ConfigError, match="seed: expected an integer, got false"):
        from_dict(RunConfig, {"capture": "c", "seed": False})


def test_scientific_notation_without_dot_is_a_float() -> None:
    # PyYAML (YAML 1.1) reads 1e3 as a string; a float field accepts it anyway
    cfg = from_dict(RunConfig, yaml.safe_load("capture: c\ncontact: {threshold_mm: 1e3}"))
    assert cfg.contact.threshold_mm == 1000.0


def test_every_problem_is_reported_at_once(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"human": {"particles": "x", "layerz": 3}, "seed": "s"})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    message = str(info.value)
    assert message.startswith("4 problems:")
    for part in ("human.layerz: unknown key", "human.particles: expected an integer", "seed: expected an integer",
                 "capture: required key missing"):
        assert part in message


def test_not_a_mapping_and_bad_yaml(tmp_path: Path) -> None:
    listing = tmp_path / "list.yaml"
    listing.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="expected a mapping of keys at the top level, got a list"):
        load_config(listing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("human: {particles: [1,\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_config(broken)
    with pytest.raises(ConfigError, match="missing.yaml: cannot read"):
        load_config(tmp_path / "missing.yaml")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"capture: \xff\xfe\n")
    with pytest.raises(ConfigError, match="binary.yaml: not a UTF-8 text file"):
        load_config(binary)


def test_set_overrides_nested_values(cfg_path: Path) -> None:
    cfg = load_config(
        cfg_path,
        ["human.particles=200", "contact.p_letgo=0.05", "human.object_context=false", "frames.stop=30"],
    )
    assert cfg.human.particles == 200
    assert cfg.contact.p_letgo == 0.05
    assert cfg.human.object_context is False
    assert cfg.frames.stop == 30
    assert cfg.human.layers == 10  # siblings keep their values


def test_set_can_change_the_value_type(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "views": {"human": "cam0"}, "init": {"pose": "groundtruth"}})
    cfg = load_config(
        cfg_path,
        ["views.human=[cam1, cam2]", "views.object=null", "init.pose=null", "init.bootstrap={layers: 4}"],
    )
    assert cfg.views.human == ("cam1", "cam2")
    assert cfg.views.object is None
    assert cfg.init.pose is None and cfg.init.bootstrap.layers == 4


def test_set_into_a_section_the_file_leaves_null(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "init": {"bootstrap": None, "pose": None}})
    cfg = load_config(cfg_path, ["init.bootstrap.particles=50"])
    assert cfg.init.bootstrap.particles == 50


@pytest.mark.parametrize(
    "override, message",
    [
        ("human.particle=200", "unknown key 'human.particle' (did you mean 'human.particles'?)"),
        ("humen.particles=200", "unknown key 'humen' (did you mean 'human'?)"),
        ("seed.value=3", "'seed' is a value, not a section"),
        ("human.particles", "expected KEY.PATH=VALUE"),
        ("human.particles=[1,", "value is not valid YAML"),
    ],
)
def test_bad_overrides_are_errors(cfg_path: Path, override: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path, [override])
    assert str(info.value).startswith(f"--set {override}:")
    assert message in str(info.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("human.particles=lots", "--set human.particles=lots: human.particles: expected an integer, got 'lots'"),
        ("views.human=[cam0, 1]", "--set views.human=[cam0, 1]: views.human[1]: expected a string, got 1"),
        ("human.layers=0", "--set human.layers=0: human: layers: must be >= 1, got 0"),
        ("seed=-1", "--set seed=-1: seed: must be an integer from 0 to 2**63-1 (9223372036854775807), got -1"),
        ("human={particles: x}", "--set human={particles: x}: human.particles: expected an integer, got 'x'"),
    ],
)
def test_bad_override_values_blame_the_override(cfg_path: Path, override: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path, [override])
    assert str(info.value) == message


def test_file_errors_still_blame_the_file(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "human": {"layers": "x"}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path, ["human.particles=5"])
    assert str(info.value) == f"{cfg_path}: human.layers: expected an integer, got 'x'"


def test_paths_are_relative_to_the_config_file(tmp_path: Path) -> None:
    path = write_yaml(
        tmp_path / "configs" / "walk.yaml",
        {"capture": "../data/walk", "output": "runs/walk.h5", "init": {"joints": "joints.csv"}},
    )
    cfg = load_config(path)
    assert cfg.capture == (tmp_path / "data" / "walk").absolute()
    assert cfg.output == (tmp_path / "configs" / "runs" / "walk.h5").absolute()
    assert cfg.init.joints == (tmp_path / "configs" / "joints.csv").absolute()


def test_pose_is_groundtruth_or_a_file(tmp_path: Path) -> None:
    path = write_yaml(tmp_path / "c" / "r.yaml", {"capture": "/abs/cap", "init": {"pose": "pose.npy"}})
    cfg = load_config(path)
    assert cfg.capture == Path("/abs/cap")
    assert cfg.init.pose == tmp_path / "c" / "pose.npy"
    write_yaml(path, {"capture": "x", "init": {"pose": "groundtruth"}})
    assert load_config(path).init.pose == "groundtruth"


def test_override_paths_are_relative_to_the_working_directory(cfg_path: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = load_config(cfg_path, ["output=out/run.h5", "init.pose=groundtruth"])
    assert cfg.output == tmp_path / "out" / "run.h5"
    assert cfg.init.pose == "groundtruth"


def test_yaml_round_trip(tmp_path: Path) -> None:
    path = write_yaml(
        tmp_path / "r.yaml",
        {"capture": "cap", "views": {"object": [], "human": ["cam1"]}, "init": {"joints": "j.csv"}, "output": "o.h5"},
    )
    cfg = load_config(path, ["human.particles=42"])
    text = config_to_yaml(cfg)
    again = tmp_path / "elsewhere" / "resolved.yaml"
    again.parent.mkdir()
    again.write_text(text)
    assert load_config(again) == cfg  # absolute paths survive a move
    data = config_to_dict(cfg)
    assert data["human"]["particles"] == 42
    assert data["views"]["object"] == [] and data["views"]["human"] == ["cam1"]
    assert data["capture"] == str(tmp_path / "cap")


def test_checks_calibration_defaults_to_error_and_takes_warn(cfg_path: Path) -> None:
    assert load_config(cfg_path).checks.calibration == "error"
    assert load_config(cfg_path, ["checks.calibration=warn"]).checks.calibration == "warn"
    write_yaml(cfg_path, {"capture": "c", "checks": {"calibration": "ignore"}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    assert f"{cfg_path}: checks.calibration: expected 'error' or 'warn', got 'ignore'" in str(info.value)


# --- what an error quotes, the seed's range, compare without object (issue 15) ----------------


def test_a_huge_file_is_quoted_in_part(tmp_path: Path) -> None:
    # 3 MB of one YAML scalar: the error quoted all of it (50 MB on stderr for a 50 MB file)
    from typer.testing import CliRunner

    from hoitrack_cli.cli.app import app

    big = tmp_path / "big.yaml"
    big.write_text("x" * 3_000_000)
    result = CliRunner().invoke(app, ["track", str(big)])
    assert result.exit_code == 2
    assert result.stderr.startswith(f"error: {big}: expected a mapping of keys at the top level, got 'xxx")
    assert "... (3000002 characters)" in result.stderr  # the repr's length: the text and its quotes
    assert len(result.stderr) < 600 and "Traceback" not in result.output


@pytest.mark.parametrize("override", ["human.particles=" + "y" * 100_000, "seed=" + "9" * 100_000,
                                      "views.human=[" + "a" * 100_000, "x" * 100_000 + "=1"])
def test_huge_override_values_are_quoted_in_part(cfg_path: Path, override: str) -> None:
    # a 100 000-digit integer is refused by Python's int() inside the YAML parser: still a ConfigError
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path, [override])
    message = str(info.value)
    assert message.startswith("--set " + override[:100]) and "characters)" in message
    assert len(message) < 1500


def test_huge_key_in_a_file_is_quoted_in_part(cfg_path: Path) -> None:
    write_yaml(cfg_path, {"capture": "c", "human": {"k" * 100_000: 1}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    assert str(info.value).startswith(f"{cfg_path}: human.kkk") and len(str(info.value)) < 1500


@pytest.mark.parametrize("seed", [2**63, -1, 10**30])
def test_seed_must_fit_the_results_files(cfg_path: Path, seed: int) -> None:
    # 2**63 passed validation, then numpy refused it when the results file stored it (OverflowError)
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path, [f"seed={seed}"])
    assert str(info.value) == (f"--set seed={seed}: seed: must be an integer from 0 to 2**63-1 "
                               f"(9223372036854775807), got {seed}")
    assert load_config(cfg_path, [f"seed={2**63 - 1}"]).seed == 2**63 - 1


def test_seed_out_of_range_exits_2_before_work(cfg_path: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hoitrack_cli.cli.app import app

    out = tmp_path / "out.h5"
    result = CliRunner().invoke(app, ["track", str(cfg_path), "--set", "seed=9223372036854775808", "-o", str(out)])
    assert result.exit_code == 2, result.output
    assert "seed: must be an integer from 0 to 2**63-1" in result.stderr and "Traceback" not in result.output
    assert not out.exists()


def test_compare_without_object_names_the_file(cfg_path: Path) -> None:
    # raised when the run was planned, naming no file; the config alone decides it
    write_yaml(cfg_path, {"capture": "c", "compare": True, "views": {"object": []}})
    with pytest.raises(ConfigError) as info:
        load_config(cfg_path)
    assert str(info.value) == (f"{cfg_path}: compare: true needs an object to compare against "
                               "(views.object is empty)")
    with pytest.raises(ConfigError, match="compare: true needs an object"):
        load_config(write_yaml(cfg_path, {"capture": "c", "compare": True}), ["views.object=[]"])
