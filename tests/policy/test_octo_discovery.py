"""LeRobot finds the plugin the way lerobot-train / lerobot-eval do: by distribution name."""

from lerobot.policies.factory import get_policy_class, make_policy_config, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins
from octo_fixtures import bowl_features, bowl_stats


def test_plugin_registers_octo_type():
    register_third_party_plugins()
    inputs, outputs = bowl_features()
    config = make_policy_config("octo", input_features=inputs, output_features=outputs, device="cpu")

    from lerobot_policy_octo import OctoConfig, OctoPolicy

    assert isinstance(config, OctoConfig) and config.type == "octo"
    assert get_policy_class("octo") is OctoPolicy


def test_factory_builds_octo_processors_with_eval_override_steps():
    register_third_party_plugins()
    inputs, outputs = bowl_features()
    config = make_policy_config("octo", input_features=inputs, output_features=outputs, device="cpu")
    preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=bowl_stats())
    names = [type(step).__name__ for step in preprocessor.steps]
    # lerobot-eval overrides these two steps by registry name; they must exist.
    assert "RenameObservationsProcessorStep" in names and "DeviceProcessorStep" in names
    assert "OctoTokenizerProcessorStep" in names
    assert [type(step).__name__ for step in postprocessor.steps][0] == "UnnormalizerProcessorStep"
