"""train() as `regsym train` calls it: with the config's seed and thread count set first
(train() sets neither; see regsym.solution.pinn.config.torch_settings)."""

from __future__ import annotations

from regsym.solution.pinn.config import TrainConfig, load_config, torch_settings
from regsym.solution.pinn.train import train

# a short random-features training with a coarse error map (4 x 4 nodes, unrefined) and tol 1e-2:
# seconds per plant, for tests that check what is learned against a closed form
SHORT_FEATURES = {
    "optim.method": "features",
    "network.features": 300,
    "sampling.n_samples": 1500,
    "validation.n_radius": 4,
    "validation.n_mu": 4,
    "validation.max_nodes": 0,
    "validation.tol": 1e-2,
}


def short_features_config(**overrides) -> TrainConfig:
    """:data:`SHORT_FEATURES` as a TrainConfig, with ``overrides`` (dotted keys) on top."""
    return load_config(None, **{**SHORT_FEATURES, **overrides})


def seeded_train(gen, cfg: TrainConfig, **options):
    """train(gen, cfg, **options) inside torch_settings(cfg.optim): the same network for the
    same config, whatever ran before."""
    with torch_settings(cfg.optim):
        return train(gen, cfg, **options)
