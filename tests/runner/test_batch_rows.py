"""A batch row does not depend on its neighbours (issue 19, item 2).

One config runs alone, in a batch of 2 and in a batch of 48 mixed configs (k, seeds,
estimators, sensor noise, MPPI sample counts, stop-on-success on and off), for 100 steps:
status, steps and in-band counts must be equal, Sigma_hat to 1e-9 (it is in fact bitwise
equal). The run happens in a subprocess per CPU capability torch can use here (the native
one and AVX2), because which ops round differently in a batch depends on the vector width:
the estimator's small-batch Python path against its tensor path differed under AVX2 only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

_SCRIPT = r"""
import json, sys
import torch
from forte_torch.runner import run_episode, run_episodes
torch.set_num_threads(1)
STEPS = 100
KS = (50.0, 120.0, 200.0, 450.0, 800.0)
ESTS = ("riemannian", "riemannian", "euclidean_clipped", "diagonal")

def mixed(i):
    c = {"scene_params": {"k": KS[i % 5]}, "seed": 100 + i, "steps": STEPS, "plots": False,
         "threads": 1, "estimator": {"kind": ESTS[i % 4]}}
    if i % 3 == 0:
        c["stop_on_success"] = False
    if i % 7 == 1:
        c["plant"] = {"faults": {"force_noise_std": 0.5}}
    if i % 11 == 2:
        c["mppi"] = {"num_samples": 64}
    return c

target = {"scene_params": {"k": 800.0}, "seed": 2, "steps": STEPS, "stop_on_success": False,
          "plots": False, "threads": 1}
alone = run_episode(target)
pair = run_episodes([mixed(0), target])[1]
batch = [mixed(i) for i in range(47)]
batch.insert(17, target)
big = run_episodes(batch)[17]
def row(s):
    return {"status": s.status, "steps": s.steps, "steps_in_band": s.steps_in_band,
            "max_consecutive_in_band": s.max_consecutive_in_band, "success_step": s.success_step,
            "sigma_hat": s.sigma_hat}
print(json.dumps({"alone": row(alone), "pair": row(pair), "batch48": row(big)}))
"""


def _capabilities() -> list[str]:
    native = torch.backends.cpu.get_cpu_capability()
    caps = [native]
    if native in ("AVX512", "AVX2") and native != "AVX2":
        caps.append("AVX2")
    return caps


@pytest.mark.slow
@pytest.mark.parametrize("capability", _capabilities())
def test_a_row_is_the_same_alone_in_a_pair_and_in_a_batch_of_48(capability):
    env = {**os.environ, "ATEN_CPU_CAPABILITY": capability.lower()}
    out = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, check=True, capture_output=True,
                         text=True, timeout=1200)
    rows = json.loads(out.stdout.strip().splitlines()[-1])
    alone = rows["alone"]
    for where in ("pair", "batch48"):
        got = rows[where]
        for key in ("status", "steps", "steps_in_band", "max_consecutive_in_band", "success_step"):
            assert got[key] == alone[key], (capability, where, key, got[key], alone[key])
        torch.testing.assert_close(torch.tensor(got["sigma_hat"], dtype=torch.float64),
                                   torch.tensor(alone["sigma_hat"], dtype=torch.float64),
                                   rtol=0.0, atol=1e-9)
