"""A bad flag value ends each safety CLI with one line naming the flag (not draccus' traceback)."""

import sys

import pytest

from safety_layer.cli import extend_detector, fit_success_model, train_detector

CLIS = [(train_detector.main, "safety-train-detector", "--batch_size=banana", "batch_size"),
        (extend_detector.main, "safety-extend-detector", "--progress=banana", "progress"),
        (fit_success_model.main, "safety-fit-success-model", "--max_components=banana", "max_components"),
        (fit_success_model.main, "safety-fit-success-model", "--max_components=0", "--max_components=0")]


@pytest.mark.parametrize(("main", "prog", "flag", "named"), CLIS)
def test_a_bad_flag_value_is_one_line_naming_the_flag(main, prog, flag, named, monkeypatch):
    argv = [prog, flag] + (["--dataset.root=/nonexistent", "--ee_pos_state_indices=[0,1,2]"]
                           if prog == "safety-fit-success-model" else [])
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as exit_:
        main()
    message = str(exit_.value.code)
    assert message.startswith(f"{prog}: error: ") and named in message
    assert "\n" not in message and "Traceback" not in message
