"""Loader throughput: how many training samples per second the data pipeline delivers."""

from __future__ import annotations

import time

import torch

from .contract import INPUT_SETS
from .data import GridDataset, Manifest, default_workers
from .normalise import compute_stats


def bench_loader(args) -> None:
    m = Manifest.read(args.data)
    samples = m.samples(args.sequences, "sparse")
    channels = INPUT_SETS[args.inputs]
    probe = GridDataset(samples[:8], channels, None)
    spec = compute_stats((probe.raw(i)[0] for i in range(len(probe))), channels)
    ds = GridDataset(samples, channels, spec, augment=True, crop=args.crop)
    workers = args.workers if args.workers is not None else default_workers()
    loader = torch.utils.data.DataLoader(ds, batch_size=args.batch_size, shuffle=True, num_workers=workers,
                                         pin_memory=torch.cuda.is_available(), drop_last=True,
                                         prefetch_factor=4 if workers else None, persistent_workers=workers > 0)
    it = iter(loader)
    next(it)  # start-up: workers fork, first batch
    t = time.perf_counter()
    n = 0
    for _ in range(args.batches):
        try:
            x, _ = next(it)
        except StopIteration:
            it = iter(loader)
            x, _ = next(it)
        n += x.shape[0]
    dt = time.perf_counter() - t
    fmt = m.ext
    print(f"loader workers={workers} batch={args.batch_size} format={fmt} "
          f"crop={'x'.join(map(str, args.crop)) if args.crop else 'none'} samples_per_s={n / dt:.1f}")
