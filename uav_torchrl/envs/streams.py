"""Per-scenario random streams: counter-based draws, so a scenario's randomness can be copied.

A batched env that draws from one ``torch.Generator`` gives scenario b numbers that depend on the
whole batch, so no other env can reproduce them. ``ScenarioStreams`` gives every scenario its own
stream instead: draw n of scenario b at call c is a hash (splitmix64) of (key[b], counter[b], n).
Copying a scenario's (key, counter) into another env (``UAVNavigationEnv.fork``) makes that env draw
the same numbers for it from then on, whatever its batch size; candidates forked from one scenario
therefore also share their random numbers (common random numbers).
"""

from __future__ import annotations

import math

import torch

_GOLDEN = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed int64
_M1 = -4658895280553007687  # 0xBF58476D1CE4E5B9
_M2 = -7723592293110705685  # 0x94D049BB133111EB


def _shr(x: torch.Tensor, bits: int) -> torch.Tensor:
    """Logical right shift of int64 (torch's >> is arithmetic)."""
    return (x >> bits) & ((1 << (64 - bits)) - 1)


def mix64(x: torch.Tensor) -> torch.Tensor:
    """splitmix64's finaliser on int64 (wrapping arithmetic): a bijection that scrambles every bit."""
    x = (x ^ _shr(x, 30)) * _M1
    x = (x ^ _shr(x, 27)) * _M2
    return x ^ _shr(x, 31)


def scenario_keys(seed: int, num_envs: int, device=None) -> torch.Tensor:
    """[B] int64: one key per scenario from the env's seed and the scenario's index."""
    base = mix64(torch.tensor([int(seed) % 2**63], dtype=torch.long, device=device))
    return mix64(base + _GOLDEN * torch.arange(1, num_envs + 1, dtype=torch.long, device=device))


class ScenarioStreams:
    """key [B] and counter [B] int64; ``uniform`` / ``normal`` draw [B, ...] and advance every counter.

    Passed where a ``torch.Generator`` is taken (``physics.rician_paths``): its ``uniform(shape)`` and
    ``normal(shape)`` replace ``torch.rand`` / ``torch.randn``; shape[0] must be B.
    """

    def __init__(self, key: torch.Tensor, counter: torch.Tensor | None = None) -> None:
        self.key = key
        self.counter = torch.zeros_like(key) if counter is None else counter

    def _bits(self, shape) -> torch.Tensor:
        b, n = shape[0], math.prod(shape[1:])
        if b != self.key.numel():
            raise ValueError(f"ScenarioStreams of {self.key.numel()} scenarios asked for a draw of shape {tuple(shape)}")
        stream = mix64(self.key * _GOLDEN + self.counter)  # [B]
        self.counter = self.counter + 1
        index = torch.arange(1, n + 1, dtype=torch.long, device=self.key.device) * _M2
        return mix64(stream[:, None] ^ index).reshape(*shape)

    def uniform(self, shape, dtype=torch.float32) -> torch.Tensor:
        """U(0, 1) of ``shape`` (24 random bits each, never 0 or 1): two per 64-bit hash, from its high
        and its low half."""
        b, n = shape[0], math.prod(shape[1:])
        bits = self._bits((b, -(-n // 2)))
        both = torch.stack([_shr(bits, 40), (bits >> 8) & 0xFFFFFF], -1).reshape(b, -1)[:, :n]
        return ((both.to(dtype) + 0.5) * 2.0**-24).reshape(*shape)

    def normal(self, shape, dtype=torch.float32) -> torch.Tensor:
        """N(0, 1) of ``shape`` (Box-Muller, one uniform pair per value)."""
        b, n = shape[0], math.prod(shape[1:])
        u = self.uniform((b, -(-n // 2), 2), dtype)
        radius, angle = torch.sqrt(-2.0 * torch.log(u[..., 0])), (2.0 * math.pi) * u[..., 1]
        pairs = torch.cat([radius * torch.cos(angle), radius * torch.sin(angle)], -1)  # [B, 2 ceil(n / 2)]
        return pairs[:, :n].reshape(*shape)

    def select(self, index: torch.Tensor) -> "ScenarioStreams":
        """The streams of scenarios ``index`` [N] (copies)."""
        return ScenarioStreams(self.key[index].clone(), self.counter[index].clone())
