"""Octo-style language-conditioned diffusion policy for LeRobot, discovered as the ``octo`` policy type.

Importing the package registers ``OctoConfig`` under ``octo``; LeRobot's
``register_third_party_plugins()`` imports it because the distribution name starts with
``lerobot_policy_``. The factory then finds ``OctoPolicy`` in ``modeling_octo`` and
``make_octo_pre_post_processors`` in ``processor_octo`` by its naming convention.
"""

from .configuration_octo import OctoConfig
from .modeling_octo import OctoPolicy
from .processor_octo import make_octo_pre_post_processors

__all__ = ["OctoConfig", "OctoPolicy", "make_octo_pre_post_processors"]
