"""`--workers=N`: a condition's episodes on N worker processes, each building its `Condition`
(env, policy, layer, detector) once, at its first episode, and keeping it for the episodes it is given."""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing.util import Finalize

import torch
from lerobot.utils.import_utils import register_third_party_plugins
from tqdm import tqdm

from safety_layer.evaluation.config import SafetyEvalPipelineConfig
from safety_layer.evaluation.runner import Condition, EpisodeResult

# This worker process's config and, once its first episode has asked for it, its condition.
_cfg: SafetyEvalPipelineConfig | None = None
_condition: Condition | None = None


def _init_worker(cfg: SafetyEvalPipelineConfig) -> None:
    global _cfg
    _cfg = cfg
    # N workers share the cores: one intra-op thread each, or they oversubscribe them.
    torch.set_num_threads(1)
    register_third_party_plugins()  # the env and policy types the config names, as the CLI registers them


def _run_episode(ep: int) -> EpisodeResult:
    global _condition
    if _condition is None:
        # Built inside a task, not in the initializer, so a build error reaches the parent as this
        # task's exception with its traceback, not as a broken pool.
        _condition = Condition(_cfg)
        # Closed as the worker exits (the pool's shutdown): its detector process and env.
        Finalize(_condition, _condition.close, exitpriority=0)
    return _condition.run(ep)


def run_in_workers(cfg: SafetyEvalPipelineConfig, workers: int) -> list[EpisodeResult]:
    """The episodes' results in episode order. An episode that raises fails the run with the worker's
    traceback (as the exception's cause), and the episodes not yet started are cancelled.

    Workers fork from a forkserver, never from this process, whose torch thread pools and GL contexts
    a fork would copy. The server imports torch and lerobot once (this module's imports) and stays up
    for later runs of this process, so a worker starts in well under a second rather than re-importing
    them as a spawned one would (tens of seconds on a loaded machine). As with any multiprocessing, a
    worker re-imports the parent's main script: a script calling this needs `if __name__ == "__main__":`."""
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])  # takes effect when the server starts, at the first run
    results: dict[int, EpisodeResult] = {}
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker, initargs=(cfg,)) as pool:
        futures = [pool.submit(_run_episode, ep) for ep in range(cfg.eval.n_episodes)]
        try:
            for future in tqdm(as_completed(futures), total=len(futures),
                               desc=f"safety-eval episodes ({workers} workers)"):
                result = future.result()
                results[result.metrics["episode_ix"]] = result
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return [results[ep] for ep in range(cfg.eval.n_episodes)]
