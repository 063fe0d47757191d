"""A state-based PPO policy (stable-baselines3) for LeRobot, discovered as the ``ppo`` policy type.

Importing the package registers ``PPOConfig`` under ``ppo``; LeRobot's ``register_third_party_plugins()``
imports it because the distribution name starts with ``lerobot_policy_``. The factory then finds
``PPOPolicy`` in ``modeling_ppo`` and ``make_ppo_pre_post_processors`` in ``processor_ppo`` by its
naming convention. ``lerobot_policy_ppo.train`` (``ppo-train``) trains it.
"""

from .configuration_ppo import PPOConfig
from .modeling_ppo import PPOPolicy
from .processor_ppo import make_ppo_pre_post_processors

__all__ = ["PPOConfig", "PPOPolicy", "make_ppo_pre_post_processors"]
