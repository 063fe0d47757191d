"""Keep every Octo test on one thread: the machine's cores are shared."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread():
    torch.set_num_threads(1)
