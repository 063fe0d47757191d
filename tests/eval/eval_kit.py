"""Constants of the eval/ smoke tests (its own module, not conftest, so that a test imports them by a name
no other test folder's conftest shadows)."""

from pathlib import Path

EVAL = Path(__file__).resolve().parents[2] / "eval"  # the repo's eval/ folder
# A detector threshold no frame reaches: the layer never alarms, so every timed step runs the policy.
NEVER_ALARMS = 1e9
