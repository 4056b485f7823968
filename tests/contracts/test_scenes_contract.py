"""Every registered scene: facts are deterministic, the plant runs finite and reproducible."""

from __future__ import annotations

import pytest
import torch

from forte_torch.sim import available_scenes, make_scene, scene_facts
from forte_torch.sim.config import FaultConfig
from forte_torch.sim.plant import Plant, PlantConfig
from forte_torch.types import SceneFacts


@pytest.mark.parametrize("name", available_scenes())
def test_facts_are_typed_and_deterministic(name: str) -> None:
    a, b = scene_facts(name), scene_facts(name)
    assert isinstance(a, SceneFacts) and a == b
    assert a.scene == name and a.description
    assert make_scene(name).facts == a


@pytest.mark.parametrize("name", available_scenes())
def test_plant_runs_finite_and_reproducible(name: str) -> None:
    cfg = PlantConfig(faults=FaultConfig(force_noise_std=0.1, pose_noise_m=0.001), seed=3)
    traces = []
    for _ in range(2):
        plant = Plant(make_scene(name), cfg)
        rows = []
        for i in range(4):
            obs = plant.control_step(torch.tensor([0.01, -0.01, -0.02 * (i % 2)]))
            rows.append(torch.cat([obs.q, obs.dq, obs.force, *obs.object_pos.values()]))
        traces.append(torch.stack(rows))
    assert traces[0].dtype == torch.float64 and traces[0].shape[-1] >= 17
    assert bool(torch.isfinite(traces[0]).all())
    torch.testing.assert_close(traces[0], traces[1], atol=0, rtol=0)
    for label in make_scene(name).object_bodies:
        assert obs.object_pos[label].shape == (3,) and obs.object_quat[label].shape == (4,)
