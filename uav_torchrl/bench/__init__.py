"""Benchmarks of the environment: a naive numpy reference to compare the batched torch env against."""

from uav_torchrl.bench.numpy_env import NumpyUAVEnv

__all__ = ["NumpyUAVEnv"]
