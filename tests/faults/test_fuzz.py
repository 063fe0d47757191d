"""Property test of the observation path: whatever the observation holds (random shapes, dtypes, NaN and
Inf, huge values, missing or foreign keys, not arrays at all), a step never raises and never executes an
action outside the envelope."""

import numpy as np
import pytest
import torch
from fault_kit import WRIST, Episode, assert_in_envelope, make_fault_layer

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

N_EXAMPLES = 2000
KEYS = (WRIST, "observation.images.scene", "observation.state", "timestamp")
DTYPES = [np.uint8, np.int64, np.float16, np.float32, np.float64, np.bool_, np.complex64]
SHAPES = st.one_of(st.sampled_from([(1, 3, 16, 16), (1, 16, 16, 3), (3, 16, 16), (1, 4), (4,), (2, 4), (1, 3, 8, 8),
                                    (), (0,), (1, 0, 16, 3)]),
                   hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=6))


@st.composite
def arrays(draw):
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    shape = draw(SHAPES)
    elements = None
    if dtype.kind == "f":
        width = 16 if dtype == np.float16 else 32
        huge = float(dtype.type(6e4 if dtype == np.float16 else 1e30))  # exactly representable
        special = st.sampled_from([np.nan, np.inf, -np.inf, huge, -huge, 0.0, 0.5, 1.0])
        elements = st.one_of(st.floats(-2.0, 2.0, width=width), special)
    value = draw(hnp.arrays(dtype, shape, elements=elements))
    return torch.from_numpy(value.copy()) if draw(st.booleans()) and dtype != np.float16 else value


VALUES = st.one_of(arrays(), st.none(), st.text(max_size=3), st.lists(st.floats(), max_size=4),
                   st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))
# Per key: keep the nominal value, drop it, or put a random one in its place.
EDITS = st.fixed_dictionaries({key: st.one_of(st.just("keep"), st.just("drop"), VALUES) for key in KEYS})


@pytest.fixture(scope="module")
def episode():
    layer = make_fault_layer()
    episode = Episode(layer)
    episode.nominal()
    yield episode
    layer.close()


def test_fuzzed_observations_never_crash_and_never_leave_the_envelope(episode):
    seen = []

    @settings(max_examples=N_EXAMPLES, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(edits=EDITS, extra=st.booleans())
    def step(edits, extra):
        obs = episode.obs()
        for key, edit in edits.items():
            if isinstance(edit, str) and edit == "drop":
                obs.pop(key, None)
            elif not (isinstance(edit, str) and edit == "keep"):
                obs[key] = edit
        if extra:
            obs["observation.images.unexpected"] = np.zeros((1, 3, 4, 4), np.float32)
        record = episode.step(obs)  # asserts a finite (1, 4) action
        assert_in_envelope(record)
        seen.append(record.fail_safe)
        if len(episode.layer.records) > 200:
            episode.layer.reset()

    step()
    assert len(seen) >= N_EXAMPLES
    assert sum(kind is not None for kind in seen) > N_EXAMPLES // 2  # most fuzzed observations are refused
