"""Statistics of evaluation runs: binomial confidence intervals and paired comparisons of two runs."""

import math
from collections import Counter

from scipy.stats import binomtest


def wilson_interval(successes: int, n: int, z: float = 1.96) -> list[float]:
    """95% Wilson score interval for a binomial proportion, in [0, 1]; sane at 0 and n successes."""
    if n == 0:
        return [0.0, 1.0]
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def rate(k: int, n: int) -> dict:
    """k of n as a count, a percentage and its 95% Wilson interval in percent."""
    return {"n": n, "k": k, "pc": 100.0 * k / n if n else float("nan"),
            "ci95_pc": [100.0 * b for b in wilson_interval(k, n)]}


def mcnemar_p(gained: int, lost: int) -> float:
    """Exact McNemar p-value: a two-sided binomial test of the discordant pairs (`gained` succeeded only
    with the treatment, `lost` only without it)."""
    return float(binomtest(gained, gained + lost).pvalue) if gained + lost else 1.0


def _replay(episode: dict, paused: bool | None = None) -> tuple:
    """What two paired runs of an episode the layer never stopped share: its outcome and length, or, where
    the layer paused a release (which makes the episode longer), where the policy first let go."""
    if paused is None:
        paused = bool(episode.get("release_pauses"))  # results from before the pause have no count
    if paused:
        return (episode.get("first_let_go_step", episode["first_release_step"]),)
    return episode["success"], episode["steps"]


def paired_comparison(baseline: list[dict], treated: list[dict]) -> dict:
    """Episode by episode, two runs on the same seeds (made with `--paired_episodes`,
    docs/decisions/0010-paired-episodes.md), e.g. without and with the layer: how many succeeded in both,
    only with the treatment, only without it, in neither; the exact McNemar p-value of the difference;
    and, as a check of the pairing, how many treated episodes saw no alarm and no fail-safe (`untouched`)
    and how many of those still ended differently, or, where a release pause made them longer, first let
    go on another step (0 when the pairing holds)."""
    by_seed = {e["seed"]: e for e in baseline}
    if sorted(by_seed) != sorted(e["seed"] for e in treated):
        raise ValueError("the two runs have different episode seeds: run both with the same --seed and "
                         "--eval.n_episodes")
    pairs = Counter((by_seed[e["seed"]]["success"], e["success"]) for e in treated)
    gained, lost = pairs[(False, True)], pairs[(True, False)]
    untouched = [e for e in treated if e["first_alarm_step"] is None and not e["fail_safe_steps"]]
    ended_differently = [e for e in untouched if _replay(e) != _replay(by_seed[e["seed"]], e.get("release_pauses"))]
    return {"n": len(treated), "both": pairs[(True, True)], "only_treated": gained, "only_baseline": lost,
            "neither": pairs[(False, False)], "mcnemar_p": mcnemar_p(gained, lost),
            "untouched": len(untouched), "untouched_differing": len(ended_differently)}
