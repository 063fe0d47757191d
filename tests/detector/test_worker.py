"""DetectorProcess: the same scores as the detector in-process, its errors, and a worker that dies or hangs."""

import os
import signal
import time

import numpy as np
import pytest
import torch
from detector_kit import make_detector

from safety_layer import MultiCameraDetector, load_detector
from safety_layer.detector.backbone import build_backbone, feature_dim
from safety_layer.detector.bank import MemoryBank
from safety_layer.detector.motion import MotionDetector, lagged_differences
from safety_layer.detector.patch_bank import PatchBank
from safety_layer.detector.worker import DetectorProcess, DetectorProcessError, DetectorTimeout

WRIST, SCENE = "observation.images.wrist", "observation.images.scene"
LOAD_TIMEOUT_S = 600.0  # a worker's imports took over 60 s on a loaded 2-core machine


@pytest.fixture(scope="module")
def saved_detector(synth_frames, tmp_path_factory):
    """A wrist frame member and a temporal scene member, so the worker must keep each episode's history."""
    bank, nominal, _ = synth_frames
    frame = make_detector(bank, camera_key=WRIST)
    frame.patch_bank = PatchBank.build(frame.feature_maps(bank), size=200)
    torch.manual_seed(0)
    motion = MotionDetector(build_backbone("resnet18", "random", feature_layer="layer2"),
                            MemoryBank.from_raw_features(torch.zeros(2, feature_dim("resnet18", "layer2"))), lag=2,
                            arch="resnet18", camera_key=SCENE, frame_hw=bank.shape[1:3], image_size=64)
    episode = np.zeros(len(bank), int)
    motion.bank = MemoryBank.from_raw_features(motion.features(lagged_differences(bank, episode, np.arange(len(bank)), 2)))
    normalizers = {WRIST: float(frame.score(nominal).max()), SCENE + "_motion": 1.0}
    directory = tmp_path_factory.mktemp("worker") / "det"
    MultiCameraDetector({WRIST: frame, SCENE + "_motion": motion}, normalizers, threshold=1.0,
                        threshold_info={"candidates": {"conformal": {"value": 1.0}, "strict": {"value": 0.5}}},
                        debounce_n=2, debounce_m=3).save_pretrained(directory)
    return directory


@pytest.fixture(scope="module")
def worker(saved_detector):
    with DetectorProcess(saved_detector, timeout_s=LOAD_TIMEOUT_S) as process:
        yield process


def test_the_worker_scores_what_the_detector_scores_in_process_history_included(saved_detector, worker, synth_frames):
    _, nominal, occluded = synth_frames
    local = load_detector(saved_detector)
    assert worker.camera_keys == local.camera_keys and worker.threshold == local.threshold
    assert worker.history_keys == local.history_keys == (SCENE,)  # what the temporal member keeps
    assert (worker.make_debouncer().n, worker.make_debouncer().m) == (2, 3)
    for det in (local, worker):
        det.reset()
    frames = np.concatenate([nominal[:4], occluded[:3]])
    for t, frame in enumerate(frames):
        views = {WRIST: frame[None], SCENE: frames[(t + 3) % len(frames)][None]}  # a new scene view each frame
        if t == 2:  # a frame the layer does not score still enters the temporal member's history
            kept = {key: views[key] for key in local.history_keys}  # all the layer hands it on such a frame
            local.observe(kept)
            worker.observe(kept)
            continue
        got, expected = worker.score_views(views), local.score_views(views)
        assert got.keys() == expected.keys()
        for name in expected:
            np.testing.assert_allclose(got[name], expected[name], rtol=1e-5)  # float rounding of another process
        if t == 0:
            first = got
    worker.reset()  # a new episode: the worker forgets the last one's frames, as the detector does
    again = worker.score_views({WRIST: frames[0][None], SCENE: frames[3][None]})
    np.testing.assert_array_equal(again[SCENE + "_motion"], first[SCENE + "_motion"])


def test_the_worker_maps_what_the_detector_maps_in_process(saved_detector, worker, synth_frames):
    _, nominal, occluded = synth_frames
    views = {WRIST: occluded[:1], SCENE: nominal[:1]}
    here = load_detector(saved_detector).anomaly_maps(views)
    there = worker.anomaly_maps(views)
    assert set(there) == set(here) == {WRIST}  # the temporal member localises nothing
    np.testing.assert_allclose(there[WRIST], here[WRIST], rtol=1e-5, atol=1e-6)


def test_a_bad_frame_raises_the_detectors_own_error_and_the_worker_carries_on(worker, synth_frames):
    worker.reset()
    _, nominal, _ = synth_frames
    with pytest.raises(ValueError, match="frames must be shaped"):
        worker.score_views({WRIST: nominal[0], SCENE: nominal[:1]})
    with pytest.raises(KeyError, match="no frames of camera"):
        worker.score_views({WRIST: nominal[:1]})
    assert np.isfinite(worker.score_views({WRIST: nominal[:1], SCENE: nominal[:1]})[WRIST]).all()
    # observe does not wait for the worker: its error comes with the next call, which is not judged.
    assert worker.observe({WRIST: nominal[:1]}) is None
    with pytest.raises(DetectorProcessError, match="observe of the previous frame raised KeyError"):
        worker.score_views({WRIST: nominal[:1], SCENE: nominal[:1]})
    assert np.isfinite(worker.score_views({WRIST: nominal[:1], SCENE: nominal[:1]})[WRIST]).all()


def test_use_threshold_switches_the_operating_point_in_the_worker(worker):
    worker.use_threshold("strict")
    assert worker.threshold == 0.5
    with pytest.raises(ValueError, match="stores no 'nope' threshold"):
        worker.use_threshold("nope")
    assert worker.threshold == 0.5
    worker.use_threshold("conformal")
    assert worker.threshold == 1.0


def test_a_directory_without_a_detector_fails_as_the_loader_does(tmp_path):
    with pytest.raises(FileNotFoundError, match="no detector directory"):
        DetectorProcess(tmp_path / "missing")
    not_a_detector = DetectorProcess(tmp_path, timeout_s=LOAD_TIMEOUT_S)  # a directory: the worker's loader judges it
    with pytest.raises(FileNotFoundError, match=f"{tmp_path} is not a detector directory"):
        not_a_detector.make_debouncer()
    with pytest.raises(DetectorProcessError, match="could not load"):
        not_a_detector.score_views({})


def test_a_worker_that_died_or_hangs_fails_this_call_and_every_later_one(saved_detector, synth_frames):
    _, nominal, _ = synth_frames
    views = {WRIST: nominal[:1], SCENE: nominal[:1]}
    died, hung = (DetectorProcess(saved_detector, timeout_s=LOAD_TIMEOUT_S) for _ in range(2))  # both load at once
    died.make_debouncer()  # loaded: it dies mid-episode
    died._process.kill()
    with pytest.raises(DetectorProcessError, match="exited"):
        died.score_views(views)
    with pytest.raises(DetectorProcessError, match="exited"):
        died.reset()

    hung.make_debouncer()
    hung.timeout_s = 1.0
    os.kill(hung._process.pid, signal.SIGSTOP)
    with pytest.raises(DetectorProcessError, match="did not answer score_views within 1 s; it was stopped"):
        hung.score_views(views)
    assert hung._process.poll() is not None  # stopped, not left behind
    with pytest.raises(DetectorProcessError, match="did not answer"):
        hung.score_views(views)


def test_the_worker_imports_the_package_the_parent_did_from_any_working_directory(saved_detector, synth_frames,
                                                                                  tmp_path, monkeypatch):
    _, nominal, _ = synth_frames
    # A working directory holding another `safety_layer` that cannot be imported: the worker must not pick
    # it up, nor need the repository as its working directory.
    (tmp_path / "safety_layer").mkdir()
    (tmp_path / "safety_layer" / "__init__.py").write_text("raise ImportError('the wrong safety_layer')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("PYTHONPATH", raising=False)
    with DetectorProcess(saved_detector, timeout_s=LOAD_TIMEOUT_S) as process:
        assert np.isfinite(process.score_views({WRIST: nominal[:1], SCENE: nominal[:1]})[WRIST]).all()


def test_a_call_past_its_deadline_raises_detector_timeout_and_the_worker_catches_up(saved_detector, synth_frames):
    """`call_timeout_s` bounds a frame's call, not the load; the late answer is read and discarded by the next
    call, which scores its own frame, and a worker late past `timeout_s` counts as hung."""
    _, nominal, occluded = synth_frames
    with DetectorProcess(saved_detector, timeout_s=LOAD_TIMEOUT_S, call_timeout_s=0.2) as process:
        process.reset()  # loaded within the long timeout, although the load takes far more than 0.2 s
        views = {WRIST: occluded[:1], SCENE: nominal[:1]}
        expected = process.score_views(views)
        os.kill(process._process.pid, signal.SIGSTOP)
        try:
            with pytest.raises(DetectorTimeout, match="did not answer score_views within its call deadline of 0.2 s"):
                process.score_views({WRIST: nominal[:1], SCENE: nominal[:1]})
            with pytest.raises(DetectorTimeout, match="still busy with the score_views"):
                process.score_views(views)  # nothing sent: the worker still owes the last answer
        finally:
            os.kill(process._process.pid, signal.SIGCONT)
        process.reset()  # a new episode, so the temporal member's history is what `expected` had
        again = process.score_views(views)
        assert again.keys() == expected.keys()
        for name in expected:
            np.testing.assert_allclose(again[name], expected[name], rtol=1e-6)

        process.timeout_s = 0.5
        os.kill(process._process.pid, signal.SIGSTOP)
        with pytest.raises(DetectorTimeout):
            process.score_views(views)
        time.sleep(0.6)  # the next call comes past `timeout_s` after the late one
        with pytest.raises(DetectorProcessError, match="did not answer score_views within 0.5 s; it was stopped") as hung:
            process.score_views(views)
        assert not isinstance(hung.value, DetectorTimeout) and process._process.poll() is not None
        with pytest.raises(DetectorProcessError, match="did not answer"):
            process.score_views(views)


def test_deadlines_must_be_positive_and_finite(saved_detector):
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="call_timeout_s must be a finite number of seconds > 0"):
            DetectorProcess(saved_detector, call_timeout_s=bad)
