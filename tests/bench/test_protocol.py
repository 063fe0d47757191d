"""Protocol files: the shipped one, the schema's refusals, the selection and the test-seed overlap rule."""

import json
from pathlib import Path

import pytest
from bench_kit import protocol_dict, write_protocol

from safety_layer.evaluation.bench.protocol import ProtocolError, load_protocol, select
from safety_layer.evaluation.bench.seeds import check_test_seeds, command_seeds, committed_seeds
from safety_layer.evaluation.bench.shards import parse_shard

REPO = Path(__file__).parents[2]


def test_the_shipped_protocol_loads_and_its_test_seeds_are_unused_by_committed_results():
    protocol, path = load_protocol("bowl-v1")
    assert path.name == "bowl-v1.yaml" and protocol.env_type == "bowl"
    assert set(protocol.seed_range("test")).isdisjoint(protocol.seed_range("dev"))
    check_test_seeds(protocol, path, REPO / "eval" / "results")  # raises on an overlap
    assert committed_seeds(REPO / "eval" / "results"), "the scan finds the committed results' seeds"
    kinds = {c.kind for c in protocol.conditions}
    assert kinds == {"no_layer", "gripper_filter", "detector", "oracle", "blind"}
    assert {s.name for s in protocol.suites} >= {"nominal", "paper", "persistent", "anytime", "unseen"}
    assert "hand_obstruction" not in protocol.design_types  # unseen types are held out


@pytest.mark.parametrize(("changes", "message"), [
    ({"conditions": [{"name": "x", "kind": "magic"}]}, r"condition 'x': unknown kind 'magic'; the kinds are no_layer"),
    ({"suites": [{"name": "nominal", "conditions": ["no_layer", "nope"]}]}, r"suite 'nominal': unknown condition\(s\) \['nope'\]"),
    ({"conditions": [{"name": "no_layer", "kind": "no_layer"}, {"name": "b", "kind": "blind"}]}, "`rate_from` names"),
    ({"seeds": {"dev": {"start": 100}, "test": {"start": 101}}}, r"dev seeds 100-101 and the test seeds 101-102 overlap"),
    ({"shares": [{"layer": "oracle", "blind": "blind", "oracle": "oracle"}]}, "shares: layer 'oracle' must name a detector"),
    ({"nominal_suite": "occluder"}, "nominal_suite 'occluder' must be one of"),
    ({"shard_size": 0}, "`shard_size` \\(0\\) must be >= 1"),
])
def test_a_bad_protocol_is_refused_naming_the_file_and_the_field(tmp_path, changes, message):
    if changes.get("nominal_suite") == "occluder":
        changes["suites"] = [{**s, "conditions": [c for c in s["conditions"] if c != "no_layer"]}
                             for s in protocol_dict()["suites"]]
    path = write_protocol(tmp_path / "p.yaml", **changes)
    with pytest.raises(ProtocolError, match=message) as error:
        load_protocol(path)
    assert str(path) in str(error.value)


def test_a_mistyped_field_gets_draccus_s_error_with_the_file(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(json.dumps({**protocol_dict(), "episodez": 3}))
    with pytest.raises(ProtocolError, match=f"protocol {path}.*episodez"):
        load_protocol(path)


def test_selection_names_are_checked_and_a_blind_condition_brings_its_detector(tmp_path):
    protocol, _ = load_protocol(write_protocol(tmp_path / "p.yaml"))
    cells = select(protocol, "dev", ["occluder"], ["blind", "no_layer"])
    assert [(s.name, [c.name for c in cs]) for s, cs in cells] == [("occluder", ["no_layer", "layer", "blind"])]
    with pytest.raises(ProtocolError, match=r"--split=val: unknown split; a protocol has the splits \['dev', 'test'\]"):
        select(protocol, "val", None, None)
    with pytest.raises(ProtocolError, match=r"--suites: unknown name\(s\) \['paper'\]; protocol reach-test has"):
        select(protocol, "dev", ["paper"], None)
    with pytest.raises(ProtocolError, match=r"--conditions: unknown name\(s\) \['oracel'\]"):
        select(protocol, "dev", None, ["oracel"])
    with pytest.raises(ProtocolError, match="--split=test runs the whole protocol"):
        select(protocol, "test", ["occluder"], None)


def test_test_seeds_used_by_a_committed_result_are_refused_with_the_seeds_and_the_file(tmp_path):
    protocol, path = load_protocol(write_protocol(tmp_path / "p.yaml"))  # test seeds 900-901
    results = tmp_path / "results"
    (results / "a" / "seed_0").mkdir(parents=True)
    (results / "a" / "seed_0" / "eval_info.json").write_text(json.dumps({"per_episode": [{"seed": 5}, {"seed": 6}]}))
    check_test_seeds(protocol, path, results)  # no overlap yet
    (results / "b").mkdir()
    (results / "b" / "eval_info.json").write_text(json.dumps({"per_episode": [{"seed": 901}]}))
    (results / "RUN.md").write_text("uv run safety-eval --eval.n_episodes=3 \\\n    --seed=899 --output_dir=x\n")
    with pytest.raises(ProtocolError, match=rf"900-901 in {results / 'RUN.md'}; 901 in {results / 'b'}"):
        check_test_seeds(protocol, path, results)
    assert command_seeds("bowl-record --seed=7 --n_episodes=2\nsafety-eval --seed=20") == {7, 8, 20}


def test_shard_flags_out_of_range_are_refused():
    assert parse_shard(None, 4) == (0, 1) and parse_shard("3/4", 4) == (3, 4)
    for value, message in [("4/4", "index i must be in 0..n-1"), ("-1/2", "index i must be in 0..n-1"),
                           ("0/0", "n >= 1"), ("1/5", "the protocol has 4 shards"), ("a/b", "expected i/n")]:
        with pytest.raises(ProtocolError, match=message):
            parse_shard(value, 4)


def test_the_door_protocol_names_the_door_suites_and_holds_out_the_unseen_types():
    from lerobot_env_bowl.anomalies import load_suite
    from lerobot_env_door.anomalies import door_suites

    protocol, path = load_protocol("door-v1")
    assert protocol.env_type == "door" and protocol.unsafe_outcomes == ["collision"]
    # Its test split has been run once, for the committed result: a second run is refused.
    with pytest.raises(ProtocolError, match=r"9200000-9200049 in .*door_v1/test/per_episode"):
        check_test_seeds(protocol, path, REPO / "eval" / "results")
    def injectors(name: str) -> set[str]:
        return set(load_suite(str(door_suites()[name]))["injectors"])

    assert set(protocol.design_types) == injectors("paper")
    assert injectors("unseen").isdisjoint(protocol.design_types)
    assert {s.anomalies for s in protocol.suites} == {None, "paper", "unseen", "paper_persistent"}
