import pytest

from safety_layer.gripper import GripperFilterConfig, GripperMajorityFilter


def test_opens_only_with_three_of_last_five_open_votes():
    f = GripperMajorityFilter(window=5, open_votes=3)
    outputs = [f(c) for c in [1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]]
    # votes: 1,2,2,3(open),3,2(window 1,0,1,0,0 -> 2 closed)...
    assert outputs == [0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0]


def test_single_spurious_open_is_ignored_and_window_slides():
    f = GripperMajorityFilter()
    assert all(f(c) == 0.0 for c in [0.0, 0.9, 0.0, 0.0, 0.0])
    assert [f(c) for c in [0.6, 0.7, 0.8]] == [0.0, 0.0, 1.0]
    # the old closed votes have slid out: two closes in a row do not close yet
    assert [f(c) for c in [0.1, 0.2, 0.3]] == [1.0, 1.0, 0.0]


def test_threshold_configurable_and_prefill():
    f = GripperMajorityFilter(window=3, open_votes=2, open_threshold=0.8)
    assert f(0.7) == 0.0 and f(0.9) == 0.0 and f(0.95) == 1.0
    f.reset(prefill=1.0)
    assert f.current == 1.0 and f(0.0) == 1.0 and f(0.0) == 0.0


def test_start_command_starts_every_episode_from_the_gripper_at_reset():
    config = GripperFilterConfig(start_command=1.0)  # the door's Panda starts with its gripper open
    f = GripperMajorityFilter.from_config(config)
    assert f.current == 1.0 and f(1.0) == 1.0  # an open gripper is not closed by the first command
    assert [f(0.0) for _ in range(3)] == [1.0, 1.0, 0.0]  # closing takes the same majority as opening
    f.reset()
    assert f.current == 1.0
    f.reset(prefill=0.0)  # an explicit prefill (the layer's hold) wins
    assert f.current == 0.0


def test_start_command_must_be_finite():
    with pytest.raises(ValueError, match="start_command"):
        GripperFilterConfig(start_command=float("nan"))
