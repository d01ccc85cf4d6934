"""Hydra entry points: ``python -m train.mappo`` and ``python -m train.evaluate`` (configs in ``train/conf``)."""
