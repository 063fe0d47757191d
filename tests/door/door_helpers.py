"""Helpers shared by the door tests (a uniquely named module: `conftest` names clash across test folders)."""

HOLD = [0, 0, 0, 0, 0, 0, 1.0]  # no motion, gripper open


def run_until(env, predicate, action=HOLD, max_steps: int = 60):
    """Steps `action` until `predicate(env)` holds; returns the last step's (obs, info)."""
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(action)
        if predicate(env) or terminated or truncated:
            return obs, info
    return obs, info
