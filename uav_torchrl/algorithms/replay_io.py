"""Save and restore a replay buffer exactly, in a compact file (``replay_buffer.pt`` of a run folder).

A transition holds an observation and the next one; the next observation of step t is, bit for bit,
the observation of step t + 1 of the same scenario (except at an episode's end and for the newest
steps), and an rss observation repeats 3 of the 4 history slots of the one before. The file stores
every frame of the observations ([N, C, ...], frame = one channel / history slot) once, with an
index per (transition, slot), and every other ``("next", X)`` row that equals some stored ``X`` row as
an index into ``X``. Frames and rows are matched by a hash of their bits, then compared bit for bit
(-0.0 is not 0.0). Values that are already quantised (the map observation's wall, occupancy and
coverage channels, the discrete actions) are stored as uint8 where the round trip is bit-exact.
Restoring gives back the storage, the writer's cursor and the prioritized sampler's trees exactly.

The file is a plain dict of tensors, numbers and strings: it loads with ``weights_only=True``.
"""

from __future__ import annotations

import os
from typing import Any

import torch
from tensordict import TensorDict

from uav_torchrl.algorithms.base import checkpoint_dir

FILENAME = "replay_buffer.pt"
_BITS = {torch.float32: torch.int32, torch.float64: torch.int64, torch.float16: torch.int16}
_CHUNK_ROWS = 2048  # rows hashed or compared at once (bounds the temporary int64 copy)


def _as_bits(rows: torch.Tensor) -> torch.Tensor:
    """[N, ...] -> [N, D] integers of the elements' bit patterns (a view for floats: -0.0 differs
    from 0.0; bool and 8-bit values widened to int32)."""
    if rows.dtype in _BITS:
        rows = rows.contiguous().view(_BITS[rows.dtype])
    elif rows.dtype in (torch.bool, torch.uint8, torch.int8):
        rows = rows.to(torch.int32)
    return rows.reshape(rows.shape[0], -1)


def _row_hash(rows: torch.Tensor) -> torch.Tensor:
    """[N, ...] -> [N] int64: a fixed random linear hash of each row's bits, in the bits' own integer
    width (products wrap around; no widening copy of the rows)."""
    if not rows.shape[0]:
        return torch.zeros(0, dtype=torch.int64)
    bits = _as_bits(rows[:1])
    info = torch.iinfo(bits.dtype)
    weights = torch.randint(info.min, info.max, (bits.shape[1],), generator=torch.Generator().manual_seed(12345),
                            dtype=bits.dtype)
    out = [(_mix(_as_bits(rows[i:i + _CHUNK_ROWS])) * weights).sum(-1, dtype=bits.dtype)
           for i in range(0, rows.shape[0], _CHUNK_ROWS)]
    return torch.cat(out).to(torch.int64)


def _mix(bits: torch.Tensor) -> torch.Tensor:
    """Fold the high bits into the low ones: float bit patterns such as 1.0 (127 * 2^23) have zero low
    bits, and a product with them would keep only a few bits of the weight (2^9 hash values)."""
    bits = bits ^ (bits >> 16)
    return bits ^ (bits >> 8)


def match_rows(rows: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
    """[N] long: for each row of ``rows`` an index j with source[j] bit-equal to it, or -1 if none."""
    if not len(rows) or not len(source):
        return torch.full((len(rows),), -1, dtype=torch.long)
    src_hash, order = torch.sort(_row_hash(source))
    h = _row_hash(rows)
    pos = torch.searchsorted(src_hash, h).clamp_max(len(src_hash) - 1)
    cand = order[pos]
    found = src_hash[pos] == h
    for i in range(0, len(rows), _CHUNK_ROWS):  # confirm bit for bit (a hash collision stays unmatched)
        sl = slice(i, i + _CHUNK_ROWS)
        same = (_as_bits(rows[sl]) == _as_bits(source[cand[sl]])).all(-1)
        found[sl] &= same
    return torch.where(found, cand, torch.full_like(cand, -1))


def _pack_plain(t: torch.Tensor) -> dict[str, Any]:
    """{"data", "dtype"}: uint8 when every value round-trips bit-exactly, else the tensor as is."""
    dtype = str(t.dtype).removeprefix("torch.")
    head = t.reshape(-1)[:4096]
    plausible = not t.is_floating_point() or bool((head == head.round()).all())  # a quick look first
    if t.dtype != torch.uint8 and t.dtype != torch.bool and t.numel() and plausible:
        small = t.to(torch.uint8)
        back = small.to(t.dtype)
        exact = bool((t >= 0).all()) and bool((t <= 255).all()) and torch.equal(_as_bits(back[None]), _as_bits(t[None]))
        if exact:
            return {"data": small, "dtype": dtype}
    return {"data": t.clone(), "dtype": dtype}


def _unpack_plain(entry: dict[str, Any]) -> torch.Tensor:
    return entry["data"].to(getattr(torch, entry["dtype"]))


def pack_tensor(t: torch.Tensor) -> dict[str, Any]:
    """A float tensor [N, C, ...] is packed channel by channel (the map observation's binary channels
    become uint8, its RSS channel stays float32); anything else as a whole."""
    if t.is_floating_point() and t.dim() >= 4:
        return {"channels": [_pack_plain(t[:, c]) for c in range(t.shape[1])]}
    return _pack_plain(t)


def unpack_tensor(entry: dict[str, Any]) -> torch.Tensor:
    if "channels" in entry:
        return torch.stack([_unpack_plain(c) for c in entry["channels"]], 1)
    return _unpack_plain(entry)


def unique_frames(obs: torch.Tensor, nxt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Frames (obs[i, c] and nxt[i, c], each [...]) stored once.

    obs, nxt: [N, C, ...]. Returns (frames [U, D], index_obs [N, C], index_next [N, C]) with
    obs[i, c] == frames[index_obs[i, c]] bit for bit. The rss observation's history (the next
    observation repeats 3 of its 4 slots) and the map's constant wall channel collapse to one frame.
    """
    n, c = obs.shape[:2]
    flat = [obs.reshape(n * c, -1), nxt.reshape(n * c, -1)]
    nc = n * c

    def take(idx: torch.Tensor) -> torch.Tensor:
        out = torch.empty(len(idx), flat[0].shape[1], dtype=obs.dtype)
        first = idx < nc
        out[first] = flat[0][idx[first]]
        out[~first] = flat[1][idx[~first] - nc]
        return out

    h = torch.cat([_row_hash(flat[0]), _row_hash(flat[1])])
    order = torch.argsort(h, stable=True)
    hs = h[order]
    starts = torch.ones(len(h), dtype=torch.bool)
    starts[1:] = hs[1:] != hs[:-1]
    positions = torch.arange(len(h))
    rep = order[torch.cummax(torch.where(starts, positions, torch.zeros_like(positions)), 0).values]
    for i in range(0, len(h), _CHUNK_ROWS):  # a hash collision keeps its own frame
        sl = slice(i, i + _CHUNK_ROWS)
        same = (_as_bits(take(order[sl])) == _as_bits(take(rep[sl]))).all(-1)
        rep[sl] = torch.where(same, rep[sl], order[sl])
    rep_of = torch.empty_like(rep)
    rep_of[order] = rep
    ids, index = torch.unique(rep_of, return_inverse=True)
    return take(ids), index[:nc].reshape(n, c), index[nc:].reshape(n, c)


def _pack_frames(frames: torch.Tensor) -> dict[str, Any]:
    """Frames [U, D]: those whose values round-trip through uint8 bit-exactly as uint8, the rest as is."""
    small = frames.to(torch.uint8)
    exact = ((frames >= 0) & (frames <= 255)).all(-1) & (_as_bits(small.to(frames.dtype)) == _as_bits(frames)).all(-1)
    return {"as_uint8": exact, "uint8": small[exact], "other": frames[~exact].clone(),
            "dtype": str(frames.dtype).removeprefix("torch.")}


def _unpack_frames(entry: dict[str, Any]) -> torch.Tensor:
    exact = entry["as_uint8"]
    dtype = getattr(torch, entry["dtype"])
    frames = torch.empty(len(exact), entry["other"].shape[1] if len(entry["other"]) else entry["uint8"].shape[1], dtype=dtype)
    frames[exact] = entry["uint8"].to(dtype)
    frames[~exact] = entry["other"]
    return frames


def pack_storage(td: TensorDict) -> dict[str, Any]:
    """[N] TensorDict -> {"/".join(key): entry}. Observations [N, C, H, W] and their next copies are
    stored as unique frames plus indices; other ("next", X) rows that equal an X row as indices."""
    flat = {"/".join(k) if isinstance(k, tuple) else k: v for k, v in td.items(True, True)}
    out: dict[str, Any] = {}
    for key, value in flat.items():
        value = value.cpu()
        source_key = key[len("next/"):] if key.startswith("next/") else None
        if f"next/{key}" in flat and value.is_floating_point() and value.dim() >= 4 and len(value):
            frames, index_obs, index_next = unique_frames(value, flat[f"next/{key}"].cpu())
            out[key] = {"frames": _pack_frames(frames), "index": index_obs.to(torch.int32), "shape": list(value.shape[2:])}
            out[f"next/{key}"] = {"frames_of": key, "index": index_next.to(torch.int32)}
        elif key in out:  # the next copy of a framed observation, done above
            continue
        elif source_key in flat and value.numel() // max(len(value), 1) > 1:
            source = flat[source_key].cpu()
            index = match_rows(value, source)
            missing = index < 0
            out[key] = {"same_as": source_key, "index": index.to(torch.int32), "rows": pack_tensor(value[missing])}
        else:
            out[key] = pack_tensor(value)
    return out


def unpack_storage(packed: dict[str, Any], n: int) -> TensorDict:
    plain, framed = {}, {}
    for key, entry in packed.items():
        if "frames" in entry:
            framed[key] = _unpack_frames(entry["frames"])
    for key, entry in packed.items():
        if "frames" in entry or "frames_of" in entry:
            frames = framed[entry.get("frames_of", key)]
            shape = packed[entry.get("frames_of", key)]["shape"]
            index = entry["index"].long()
            plain[key] = frames[index.reshape(-1)].reshape(*index.shape, *shape)
        elif "same_as" not in entry:
            plain[key] = unpack_tensor(entry)
    for key, entry in packed.items():
        if "same_as" in entry:
            source = plain[entry["same_as"]]
            index = entry["index"].long()
            value = source[index.clamp_min(0)]  # advanced indexing: already a copy
            value[index < 0] = unpack_tensor(entry["rows"])
            plain[key] = value
    return TensorDict({tuple(k.split("/")): v for k, v in plain.items()}, batch_size=[n])


def _tree_device(sampler) -> torch.device:
    device = getattr(sampler, "device", None)
    return torch.device(device) if device is not None else torch.device("cpu")


def _multistep_transforms(rb) -> list:
    """The buffer's MultiStepTransform instances (its transform may be a Compose), in order."""
    from torchrl.envs.transforms import Compose, MultiStepTransform

    transform = getattr(rb, "_transform", None)
    parts = list(transform.transforms) if isinstance(transform, Compose) else [transform]
    return [t for t in parts if isinstance(t, MultiStepTransform)]


def save_replay_buffer(rb, path: str, frames: int) -> None:
    """Write the buffer's rows, writer cursor and priority trees to ``path`` (atomically).

    ``frames``: the training frames at this point; ``load_replay_buffer`` checks it against the
    checkpoint's, so a buffer file from another moment of the run is never loaded.
    """
    n = len(rb)
    state: dict[str, Any] = {"frames": int(frames), "len": n, "writer": dict(rb._writer.state_dict())}
    state["storage"] = pack_storage(rb._storage._storage[:n]) if n else {}
    sampler = rb._sampler
    if hasattr(sampler, "_sum_tree"):  # PrioritizedSampler: the sum and min trees over the capacity
        idx = torch.arange(sampler._max_capacity, device=_tree_device(sampler))
        value, index = sampler._max_priority
        state["sampler"] = {
            "sum_tree": torch.as_tensor(sampler._sum_tree[idx]).cpu().clone(),
            "min_tree": torch.as_tensor(sampler._min_tree[idx]).cpu().clone(),
            "max_priority": [None if value is None else float(value), None if index is None else int(index)],
            "alpha": float(sampler._alpha), "beta": float(sampler._beta), "eps": float(sampler._eps),
        }
    # MultiStepTransform (n-step returns) holds the last n steps of every scenario until their returns are known
    state["multistep"] = [None if t._buffer is None else {"data": t._buffer.to_dict(), "batch_size": list(t._buffer.batch_size)}
                          for t in _multistep_transforms(rb)]
    tmp = f"{path}.tmp.{os.getpid()}"
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_replay_buffer(rb, path: str, frames: int) -> None:
    """Refill an empty ``rb`` (built with the run's settings) from ``save_replay_buffer``'s file."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    if state["frames"] != frames:
        raise ValueError(f"replay buffer {path!r} was saved at {state['frames']} frames, the checkpoint at {frames}")
    n = state["len"]
    if n:  # straight into the storage: the rows were written through the buffer's transforms already
        rb._storage.set(torch.arange(n), unpack_storage(state["storage"], n).to(rb._storage.device))
    for t, saved in zip(_multistep_transforms(rb), state.get("multistep", [])):
        t._buffer = None if saved is None else TensorDict(saved["data"], batch_size=saved["batch_size"])
    rb._writer.load_state_dict(state["writer"])
    if "sampler" in state:
        s, sampler = state["sampler"], rb._sampler
        device = _tree_device(sampler)  # the trees live on the GPU when the storage does
        idx = torch.arange(sampler._max_capacity, device=device)
        sampler._sum_tree[idx] = s["sum_tree"].to(device)
        sampler._min_tree[idx] = s["min_tree"].to(device)
        value, index = s["max_priority"]
        sampler._max_priority = (None if value is None else torch.tensor(value, device=device),
                                 None if index is None else torch.tensor(index, device=device))
        sampler._alpha, sampler._beta, sampler._eps = s["alpha"], s["beta"], s["eps"]


def save_run_buffer(rb, run_dir: str, frames: int) -> str:
    """``save_replay_buffer`` into run_dir/replay_buffer.pt; returns the file name checkpoint.pt
    records (written first: checkpoint.pt names its frames)."""
    save_replay_buffer(rb, os.path.join(run_dir, FILENAME), frames)
    return FILENAME


def load_run_buffer(rb, resume: str, ckpt: dict[str, Any]) -> None:
    """Refill ``rb`` from the buffer file that ``ckpt`` (the checkpoint of ``resume=``, a run folder
    or its checkpoint.pt) names, checked against its frames."""
    load_replay_buffer(rb, os.path.join(checkpoint_dir(resume), ckpt["buffer_file"]), ckpt["frames"])
