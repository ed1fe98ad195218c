"""In-memory caches of frozen encoders' outputs: the VAE's latent distributions, keyed by the content of
what was encoded, and the text encoder's instruction embeddings, keyed by the text. Both are kept in CPU
memory (not the accelerator's), and handed out on the device of the request.

Training encodes the same frames every epoch with a VAE that does not change, so the (mean, std) of
each frame (SVD) or clip (CogVideoX) is kept after its first encoding and the latent *sample* is still
drawn fresh each step from the cached distribution, with the same random draws: the losses equal
the uncached run's to float rounding (1e-7 relative in the tests).
Keys are hashes of the input tensors' bytes, so a resized, re-cropped or edited frame is a new entry
and a stale entry cannot be hit.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import torch

DEFAULT_MAX_BYTES = 4 * 2**30  # past this the cache stops growing (later items are encoded every time)


class LatentDistCache:
    """(mean, std) per encoded item, by the blake2b hash of the item's bytes."""

    def __init__(self, max_bytes: int = DEFAULT_MAX_BYTES) -> None:
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self._store: dict[bytes, tuple[torch.Tensor, torch.Tensor]] = {}

    def __len__(self) -> int:
        return len(self._store)

    @staticmethod
    def key(item: torch.Tensor) -> bytes:
        """The content key of one input item (any dtype or device)."""
        data = item.detach().contiguous().cpu()
        digest = hashlib.blake2b(data.view(torch.uint8).numpy().tobytes(), digest_size=16)
        digest.update(str((tuple(data.shape), data.dtype)).encode())
        return digest.digest()

    def lookup(self, items: torch.Tensor, encode: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) stacked over `items` (N, ...): cached ones are reused, the rest go through `encode`
        (a sub-batch (n, ...) -> (mean, std) each (n, ...)) once and are stored."""
        keys = [self.key(x) for x in items]
        missing = [i for i, k in enumerate(keys) if k not in self._store]
        self.hits += len(keys) - len(missing)
        self.misses += len(missing)
        fresh: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
        if missing:
            mean, std = encode(items[missing])
            for j, i in enumerate(missing):
                fresh[i] = (mean[j].detach(), std[j].detach())
                size = fresh[i][0].nbytes + fresh[i][1].nbytes
                if self.nbytes + size <= self.max_bytes:
                    self._store[keys[i]] = (fresh[i][0].cpu(), fresh[i][1].cpu())
                    self.nbytes += size
        device = fresh[missing[0]][0].device if missing else items.device
        pairs = [fresh[i] if i in fresh else self._store[k] for i, k in enumerate(keys)]
        return (torch.stack([p[0].to(device) for p in pairs]), torch.stack([p[1].to(device) for p in pairs]))


class TextEmbeddingCache:
    """The frozen text encoder's embedding of each instruction, by the instruction's text (CPU memory)."""

    def __init__(self, max_bytes: int = DEFAULT_MAX_BYTES * 4) -> None:
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self._store: dict[str, torch.Tensor] = {}

    def __len__(self) -> int:
        return len(self._store)

    def __contains__(self, text: str) -> bool:
        return text in self._store

    def covers(self, texts: list[str]) -> bool:
        """Whether every one of `texts` is cached."""
        return all(t in self._store for t in texts)

    def lookup(self, texts: list[str], encode: Callable[[list[str]], torch.Tensor],
               device: torch.device | str) -> torch.Tensor:
        """The embeddings (N, L, D) of `texts` on `device`: cached ones reused, the others encoded once
        (`encode` takes a list of texts) and stored while the cache has room."""
        missing = sorted({t for t in texts if t not in self._store})
        fresh: dict[str, torch.Tensor] = {}
        if missing:
            out = encode(missing).detach()
            for text, emb in zip(missing, out, strict=True):
                fresh[text] = emb.cpu()
                if self.nbytes + emb.nbytes <= self.max_bytes:
                    self._store[text] = fresh[text]
                    self.nbytes += emb.nbytes
        return torch.stack([fresh[t] if t in fresh else self._store[t] for t in texts]).to(device)
