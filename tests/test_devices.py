"""device="cuda" without CUDA is one clear error for every algorithm (SB3 alone would train on the CPU)."""

import pytest
import torch as th

from sb3_ma2dbt import registry
from sb3_ma2dbt.common.devices import check_device


def test_check_device_accepts_the_cpu_and_auto():
    for device in ("auto", "cpu", th.device("cpu")):
        check_device(device)


@pytest.mark.parametrize("name", list(registry.ALGORITHMS))
def test_an_absent_cuda_device_is_refused(name):
    cls = registry.algorithm(name).load()
    env = "CoordinationGame-v0"
    # Without CUDA any CUDA device is absent; with it, an index past the last device is.
    device = "cuda:99" if th.cuda.is_available() else "cuda"
    match = "only .* CUDA device" if th.cuda.is_available() else "CUDA is not available"
    args = (env,) if name == "ippo" else ("MlpPolicy", env)
    with pytest.raises(ValueError, match=match):
        cls(*args, device=device)
