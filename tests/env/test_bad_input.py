"""Bad input to the env and the recorder: one clear error naming the file or flag, the field and what
is accepted, before anything is built, recorded or looked up on the Hub."""

import sys

import pytest
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot_env_bowl import record as rec
from lerobot_env_bowl.anomalies import AnomalySchedule, AnomalySpecError, available_suites
from lerobot_env_bowl.configuration_bowl import BowlEnvConfig

SHIPPED = {"all", "paper", "paper_fixed_onset", "unseen"}


def write_suite(tmp_path, text: str):
    path = tmp_path / "suite.yaml"
    path.write_text(text)
    return path


def test_a_yaml_syntax_error_names_the_file_and_line(tmp_path):
    path = write_suite(tmp_path, "description: broken\ninjectors:\n  bowl_covered: {onset: [1, 2}\n")
    with pytest.raises(AnomalySpecError) as error:
        AnomalySchedule.from_spec(str(path))
    message = str(error.value)
    assert str(path) in message and "line 3" in message and "\n" not in message
    assert error.value.__cause__ is None and error.value.__suppress_context__  # one error, not yaml's chain


@pytest.mark.parametrize(("entry", "field", "accepted"), [
    ("bowl_covered: {onset: banana}", "onset", "a number or [low, high]"),
    ("bowl_covered: {onset: [1, 2, 3]}", "onset", "a number or [low, high]"),
    ("bowl_covered: {onset: [3, 1]}", "onset", "0 <= low <= high"),
    ("bowl_covered: {duration: -1}", "duration", "0 <= low <= high"),
    ("bowl_covered: {at_start: 1.5}", "at_start", "a number in [0, 1]"),
    ("bowl_covered: {at_start: yes}", "at_start", "a number in [0, 1]"),
    ("bowl_covered: {approach_radius: 0}", "approach_radius", "> 0"),
    ("bowl_covered: {weight: 0}", "weight", "a number > 0"),
    ("bowl_covered: {opacity: 0.5}", "opacity", "it accepts"),
    ("camera_covered: {coverage: [0.5, 2]}", "coverage", "<= 1"),
    ("bowl_removed: {return_elsewhere: 2}", "return_elsewhere", "a number in [0, 1]"),
    ("lighting_change: {bright_probability: -0.1}", "bright_probability", "a number in [0, 1]"),
    ("hand_obstruction: {slide_s: fast}", "slide_s", ">= 0"),
    ("bowl_covered: 0.5", "its parameters", "a mapping"),
])
def test_a_bad_suite_field_names_the_file_entry_field_and_accepted_values(tmp_path, entry, field, accepted):
    path = write_suite(tmp_path, f"injectors:\n  {entry}\n")
    with pytest.raises(AnomalySpecError) as error:
        AnomalySchedule.from_spec(str(path))
    message = str(error.value)
    name = entry.split(":")[0]
    assert str(path) in message and f"injector {name!r}" in message, message
    assert field in message and accepted in message, message


@pytest.mark.parametrize(("text", "expected"), [
    ("injectors: {}\n", "non-empty mapping"),
    ("- bowl_covered\n", "must be a mapping"),
    ("injector:\n  bowl_covered: {}\n", "unknown key(s) ['injector']"),
    ("injectors:\n  bowl_coverd: {}\n", "registered injectors: ['bowl_covered'"),
    ("injectors: {bowl_covered: {}}\nnominal_fraction: 1.5\n", "nominal_fraction is a probability"),
    ("injectors: {bowl_covered: {}}\ntiming: {onset_s: 1}\n", "it accepts ['onset', 'at_start'"),
    ("injectors: {bowl_covered: {}}\ntiming: {onset: banana}\n", "onset"),
    ("injectors: {bowl_covered: {}}\nimports: no_such_module_xyz\n", "a list of module names"),
    ("injectors: {bowl_covered: {}}\nimports: [no_such_module_xyz]\n", "cannot import 'no_such_module_xyz'"),
])
def test_a_bad_suite_structure_names_the_file_and_what_a_suite_accepts(tmp_path, text, expected):
    path = write_suite(tmp_path, text)
    with pytest.raises(AnomalySpecError) as error:
        AnomalySchedule.from_spec(str(path))
    assert str(path) in str(error.value) and expected in str(error.value), str(error.value)


def test_an_unknown_suite_lists_the_shipped_suites(tmp_path):
    assert set(available_suites()) >= SHIPPED
    for spec in ("papr", str(tmp_path / "missing.yaml")):
        with pytest.raises((AnomalySpecError, FileNotFoundError)) as error:
            AnomalySchedule.from_spec(spec)
        assert all(name in str(error.value) for name in SHIPPED), str(error.value)


def test_bad_entries_of_an_anomaly_list_name_the_entry():
    with pytest.raises(AnomalySpecError, match=r"anomalies entry 1 \('motion_blur'\): onset .*got 'soon'"):
        AnomalySchedule.from_spec(["bowl_covered", {"type": "motion_blur", "onset": "soon"}])
    with pytest.raises(AnomalySpecError, match="anomalies entry 0 must be an injector name"):
        AnomalySchedule.from_spec([{"onset": 1.0}])


def test_the_shipped_suites_pass_their_checks():
    for name in SHIPPED:
        assert AnomalySchedule.from_spec(name).injectors


@pytest.mark.parametrize(("field", "value"), [("fps", 0), ("fps", 1000), ("episode_length", 0), ("image_size", 0),
                                              ("image_size", 4096), ("render_size", -1), ("phrasings", "test"),
                                              ("target_colour", "purple"), ("task", "BowlStack-v0")])
def test_env_config_ranges_and_choices_name_the_flag(field, value):
    with pytest.raises(ValueError, match=rf"--env\.{field}="):
        BowlEnvConfig(**{field: value})


@pytest.fixture
def no_hub(monkeypatch):
    """Fails the test if the recorder gets as far as loading a policy config or a dataset, where a path
    that is not local would become a Hub lookup."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")

    def refuse(*args, **kwargs):
        raise AssertionError("the recorder went on to load a policy or dataset, a possible Hub lookup")

    monkeypatch.setattr(PreTrainedConfig, "from_pretrained", refuse)
    monkeypatch.setattr(LeRobotDataset, "resume", refuse)
    monkeypatch.setattr(LeRobotDataset, "create", refuse)


def run_cli(monkeypatch, *args) -> str:
    """`bowl-record ARGS` in-process; the message it exits with."""
    monkeypatch.setattr(sys, "argv", ["bowl-record", *args])
    with pytest.raises(SystemExit) as exit_info:
        rec.main()
    assert exit_info.value.code not in (0, None)
    return str(exit_info.value.code)


@pytest.mark.parametrize(("args", "expected"), [
    (["--n_episodes=-1"], "--n_episodes=-1"),
    (["--n_episodes=0"], "--n_episodes=0"),
    (["--seed=-3"], "--seed=-3"),
    (["--expert_noise=-1"], "--expert_noise=-1"),
    (["--env.fps=0"], "--env.fps=0"),
    (["--env.image_size=100000"], "--env.image_size=100000"),
    (["--env.episode_length=0"], "--env.episode_length=0"),
    (["--anomalies=papr"], "not a suite ['all', 'anytime', 'paper'"),
    (["--policy.path=does/not/exist"], "--policy.path=does/not/exist"),
])
def test_bowl_record_refuses_bad_flags_before_recording(monkeypatch, tmp_path, no_hub, args, expected):
    root = tmp_path / "ds"
    message = run_cli(monkeypatch, f"--root={root}", *args)
    assert message.startswith("bowl-record: error: ") and expected in message, message
    assert "Traceback" not in message and not root.exists()


def test_bowl_record_names_a_bad_suite_file_and_line(monkeypatch, tmp_path, no_hub):
    suite = write_suite(tmp_path, "injectors:\n  bowl_covered: {onset: banana}\n")
    message = run_cli(monkeypatch, f"--root={tmp_path / 'ds'}", f"--anomalies={suite}")
    assert str(suite) in message and "'bowl_covered'" in message and "onset" in message, message
    broken = write_suite(tmp_path, "injectors:\n  bowl_covered: {onset: [1, 2}\n")
    message = run_cli(monkeypatch, f"--root={tmp_path / 'ds'}", f"--anomalies={broken}")
    assert str(broken) in message and "line 2" in message, message


def test_resuming_a_root_without_a_dataset_is_an_error_not_a_hub_lookup(monkeypatch, tmp_path, no_hub):
    root = tmp_path / "not_a_dataset"
    root.mkdir()
    message = run_cli(monkeypatch, f"--root={root}", "--resume=true")
    assert f"--root={root}" in message and "meta/info.json" in message, message
    message = run_cli(monkeypatch, f"--root={root}")
    assert "--resume=true" in message, message


def test_a_policy_directory_without_config_is_an_error_not_a_hub_lookup(monkeypatch, tmp_path, no_hub):
    checkpoint = tmp_path / "pretrained_model"
    checkpoint.mkdir()
    message = run_cli(monkeypatch, f"--root={tmp_path / 'ds'}", f"--policy.path={checkpoint}")
    assert "has no config.json" in message and "not downloaded" in message, message


def test_valid_flags_still_parse(monkeypatch, tmp_path):
    from lerobot.configs import parser

    monkeypatch.setattr(sys, "argv", ["bowl-record", f"--root={tmp_path / 'ds'}", "--n_episodes=3", "--seed=0",
                                      "--anomalies=paper", "--env.image_size=64", "--env.target_colour=red"])
    cfg = parser.wrap()(_identity)()  # the config bowl-record would record with
    assert cfg.n_episodes == 3 and cfg.env.anomalies == "paper" and cfg.env.image_size == 64


def _identity(cfg: rec.RecordConfig) -> rec.RecordConfig:
    return cfg


def test_an_anomaly_that_is_never_removed_is_valid(tmp_path):
    path = write_suite(tmp_path, "injectors:\n  bowl_upside_down: {duration: .inf, at_start: 1.0}\n")
    (injector,) = AnomalySchedule.from_spec(str(path)).injectors
    assert injector.duration_range == (float("inf"), float("inf"))
    with pytest.raises(AnomalySpecError, match="duration"):
        AnomalySchedule.from_spec([{"type": "bowl_upside_down", "duration": float("nan")}])
