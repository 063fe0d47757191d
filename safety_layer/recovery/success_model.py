"""Success model F: a Gaussian mixture over the start end-effector positions of successful episodes.

ER3 restarts the policy from a pose drawn from F (paper Sec. III-C). Unlike the authors' code, the
number of components is chosen by BIC with a fixed seed, samples outside the workspace or outside the
box of the start poses it was fit on are rejected, and the model is stored as plain JSON (no pickle), so
it can be read and audited anywhere.
"""

import json
from pathlib import Path

import numpy as np
from sklearn.mixture import GaussianMixture

SUCCESS_MODEL_FILENAME = "success_model.json"


class SuccessModel:
    """A fitted mixture with full covariances; sampling needs only numpy.

    `support_low` / `support_high` bound the poses of the episodes it was fit on: a mixture's tails reach
    poses no successful episode started from (a single Gaussian fit to a uniform start box puts a fifth of
    its mass outside the box), so sampling keeps to that box as well as to the workspace.
    """

    def __init__(
        self,
        weights: np.ndarray,
        means: np.ndarray,
        covariances: np.ndarray,
        metadata: dict | None = None,
        support_low: np.ndarray | None = None,
        support_high: np.ndarray | None = None,
        source: str = "the success model",
    ):
        self.source = source  # what errors name: the file it was loaded from, when it was
        self.weights = np.asarray(weights, dtype=np.float64)
        self.means = np.asarray(means, dtype=np.float64)
        self.covariances = np.asarray(covariances, dtype=np.float64)
        k, d = self.means.shape
        if self.weights.shape != (k,) or self.covariances.shape != (k, d, d):
            raise ValueError(
                f"inconsistent mixture: weights {self.weights.shape}, means {self.means.shape}, "
                f"covariances {self.covariances.shape}; expected (K,), (K, D), (K, D, D)"
            )
        if (support_low is None) != (support_high is None):
            raise ValueError("give both support_low and support_high, or neither")
        self.support_low = None if support_low is None else np.asarray(support_low, dtype=np.float64)
        self.support_high = None if support_high is None else np.asarray(support_high, dtype=np.float64)
        if self.support_low is not None and (self.support_low.shape != (d,) or self.support_high.shape != (d,)):
            raise ValueError(f"support bounds must have shape ({d},), got {self.support_low.shape} and "
                             f"{self.support_high.shape}")
        self.metadata = metadata or {}

    def check_fits(self, ee_pos_state_indices: list[int], workspace_low: list[float],
                   workspace_high: list[float]) -> None:
        """Raises ValueError, naming the source and the fix, unless the model can give ER3 its targets: one
        dimension per EE position component, finite parameters, and poses drawable inside the workspace
        and the fitted box (checked by drawing a few with a fixed seed), so ER3 never fails mid-episode."""
        d = len(ee_pos_state_indices)
        if self.dim != d:
            raise ValueError(f"{self.source}: fitted on {self.dim}-dimensional poses, but the layer's "
                             f"layout.ee_pos_state_indices {list(ee_pos_state_indices)} give {d}; refit it with "
                             "safety-fit-success-model on this robot's layout")
        params = [self.weights, self.means, self.covariances]
        if self.support_low is not None:
            params += [self.support_low, self.support_high]
        if not all(np.all(np.isfinite(p)) for p in params) or not np.all(self.weights > 0):
            raise ValueError(f"{self.source}: weights, means, covariances or support are not finite (or a "
                             "weight is not > 0); refit it with safety-fit-success-model")
        try:
            self.sample(8, np.random.default_rng(0), np.asarray(workspace_low, float),
                        np.asarray(workspace_high, float), max_draws_per_sample=200)
        except RuntimeError as error:
            raise ValueError(f"{self.source}: its poses lie outside layout.workspace_low/high "
                             f"{list(workspace_low)}..{list(workspace_high)} ({error})") from error

    @property
    def n_components(self) -> int:
        return len(self.weights)

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    @classmethod
    def fit(cls, start_poses: np.ndarray, max_components: int = 6, seed: int = 0) -> "SuccessModel":
        """Fits one GMM per component count and keeps the lowest BIC.

        Counts whose parameters outnumber the poses are skipped: with few poses (the paper had 45) a
        full-covariance component can collapse onto a handful of points and win BIC on a degenerate
        likelihood, so k only goes up to N / (parameters per component).
        """
        x = np.asarray(start_poses, dtype=np.float64)
        if x.ndim != 2 or len(x) < 2:
            raise ValueError(f"need at least 2 successful start poses as an (N, D) array, got shape {x.shape}")
        d = x.shape[1]
        params_per_component = d + d * (d + 1) // 2 + 1
        candidates = range(1, max(1, min(max_components, len(x) // params_per_component)) + 1)
        fits = [GaussianMixture(k, covariance_type="full", random_state=seed, reg_covar=1e-6).fit(x)
                for k in candidates]
        bics = [float(g.bic(x)) for g in fits]
        best = fits[int(np.argmin(bics))]
        metadata = {"n_samples": len(x), "bic": dict(zip([str(k) for k in candidates], bics, strict=True)),
                    "seed": seed}
        return cls(best.weights_, best.means_, best.covariances_, metadata,
                   support_low=x.min(axis=0), support_high=x.max(axis=0))

    @classmethod
    def from_dataset(
        cls,
        repo_id: str,
        root: str | Path,
        ee_pos_state_indices: list[int],
        max_components: int = 6,
        seed: int = 0,
        state_key: str = "observation.state",
        success_key: str | None = "next.success",
    ) -> "SuccessModel":
        """Fits on each successful episode's first-frame EE position, read from the parquet columns only.
        `success_key=None`: every episode counts as successful (teleoperated demos kept only when they
        succeeded, as lerobot-record writes no outcome column); the metadata records which it was."""
        starts, outcomes = load_start_poses(repo_id, root, ee_pos_state_indices, state_key, success_key)
        if not outcomes.any():
            raise ValueError(f"dataset {repo_id} at {root} has no successful episode ({success_key} never true)")
        model = cls.fit(starts[outcomes], max_components=max_components, seed=seed)
        model.metadata.update({"dataset": repo_id, "n_episodes": len(outcomes),
                               "n_successful": int(outcomes.sum()), "success_key": success_key,
                               "all_episodes_successful": success_key is None,
                               "ee_pos_state_indices": list(ee_pos_state_indices)})
        return model

    def sample(
        self,
        n: int,
        rng: np.random.Generator,
        workspace_low: np.ndarray,
        workspace_high: np.ndarray,
        max_draws_per_sample: int = 1000,
    ) -> np.ndarray:
        """Draws n poses inside the workspace [low, high] and the support by rejection; raises if the
        model's mass there is (nearly) nil."""
        low, high = np.asarray(workspace_low, float), np.asarray(workspace_high, float)
        if low.shape != (self.dim,) or high.shape != (self.dim,):
            raise ValueError(f"workspace bounds must have shape ({self.dim},), got {low.shape} and {high.shape}")
        if self.support_low is not None:
            low, high = np.maximum(low, self.support_low), np.minimum(high, self.support_high)
        accepted: list[np.ndarray] = []
        drawn = 0
        while sum(len(a) for a in accepted) < n:
            if drawn >= n * max_draws_per_sample:
                got = sum(len(a) for a in accepted)
                raise RuntimeError(
                    f"success model: only {got} of {n} samples fell inside the workspace and the fitted "
                    f"poses' box, {low.tolist()}..{high.tolist()}, after {drawn} draws; the model's means "
                    f"are {self.means.tolist()}. "
                    "Check that the workspace config and the model's EE state indices use the same frame "
                    "and units, or refit the model on this setup's episodes."
                )
            batch = self._draw(max(n, 64), rng)
            drawn += len(batch)
            accepted.append(batch[np.all((batch >= low) & (batch <= high), axis=1)])
        return np.concatenate(accepted)[:n]

    def _draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        components = rng.choice(self.n_components, size=n, p=self.weights / self.weights.sum())
        out = np.empty((n, self.dim))
        for k in range(self.n_components):
            idx = components == k
            out[idx] = rng.multivariate_normal(self.means[k], self.covariances[k], size=int(idx.sum()))
        return out

    def save(self, path: str | Path) -> Path:
        """Writes JSON; a directory path gets `success_model.json` inside it."""
        path = Path(path)
        if path.suffix != ".json":
            path.mkdir(parents=True, exist_ok=True)
            path = path / SUCCESS_MODEL_FILENAME
        payload = {"weights": self.weights.tolist(), "means": self.means.tolist(),
                   "covariances": self.covariances.tolist(), "metadata": self.metadata}
        if self.support_low is not None:
            payload |= {"support_low": self.support_low.tolist(), "support_high": self.support_high.tolist()}
        path.write_text(json.dumps(payload, indent=2))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "SuccessModel":
        path = Path(path)
        if path.is_dir():
            path = path / SUCCESS_MODEL_FILENAME
        if not path.is_file():
            raise FileNotFoundError(f"no success model at {path}; fit one with `safety-fit-success-model`")
        try:
            payload = json.loads(path.read_text())
            # Files written before the support was stored have none: they sample within the workspace only.
            return cls(payload["weights"], payload["means"], payload["covariances"], payload.get("metadata"),
                       payload.get("support_low"), payload.get("support_high"), source=str(path))
        except (ValueError, KeyError, TypeError) as error:  # JSONDecodeError is a ValueError
            raise ValueError(f"{path}: not a success model written by safety-fit-success-model "
                             f"({type(error).__name__}: {error}); refit it") from error


def load_start_poses(
    repo_id: str,
    root: str | Path,
    ee_pos_state_indices: list[int],
    state_key: str = "observation.state",
    success_key: str | None = "next.success",
) -> tuple[np.ndarray, np.ndarray]:
    """Returns (start EE positions (E, D), episode succeeded (E,)) without decoding any video;
    `success_key=None` counts every episode as successful."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=root, download_videos=False)
    if state_key not in dataset.features:
        raise ValueError(f"dataset {repo_id} at {root} has no column {state_key!r}; it has {sorted(dataset.features)}")
    if success_key is not None and success_key not in dataset.features:
        raise ValueError(f"dataset {repo_id} at {root} has no column {success_key!r} (lerobot-record writes none); "
                         "if every episode kept is a successful demonstration, pass "
                         "--all_episodes_successful=true (success_key=None), else name the outcome column with "
                         f"--success_key; it has {sorted(dataset.features)}")
    keys = ["episode_index", "frame_index", state_key] + ([success_key] if success_key is not None else [])
    columns = dataset.hf_dataset.select_columns(keys).with_format("numpy")[:]
    episodes = np.asarray(columns["episode_index"]).reshape(-1)
    frames = np.asarray(columns["frame_index"]).reshape(-1)
    states = np.asarray(columns[state_key], dtype=np.float64).reshape(len(episodes), -1)
    success = (np.ones(len(episodes), dtype=bool) if success_key is None
               else np.asarray(columns[success_key]).reshape(len(episodes), -1).any(axis=1))
    episode_ids = np.unique(episodes)
    starts = np.empty((len(episode_ids), len(ee_pos_state_indices)))
    outcomes = np.zeros(len(episode_ids), dtype=bool)
    for i, ep in enumerate(episode_ids):
        rows = np.flatnonzero(episodes == ep)
        first = rows[np.argmin(frames[rows])]
        starts[i] = states[first][list(ee_pos_state_indices)]
        outcomes[i] = success[rows].any()
    return starts, outcomes
