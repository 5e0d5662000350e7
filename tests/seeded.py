"""train() as `regsym train` calls it: with the config's seed and thread count set first
(train() sets neither; see regsym.solution.pinn.config.torch_settings)."""

from __future__ import annotations

from regsym.solution.pinn.config import TrainConfig, torch_settings
from regsym.solution.pinn.train import train


def seeded_train(gen, cfg: TrainConfig, **options):
    """train(gen, cfg, **options) inside torch_settings(cfg.optim): the same network for the
    same config, whatever ran before."""
    with torch_settings(cfg.optim):
        return train(gen, cfg, **options)
