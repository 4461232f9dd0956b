"""Loader throughput: how many training samples per second the data pipeline delivers, for a
dataset written by ``semgrid dataset`` and for raw scans whose layers the workers compute."""

from __future__ import annotations

import time

import torch

from .contract import INPUT_SETS
from .data import GridDataset, Manifest, default_workers
from .normalise import compute_stats


def repeated(samples, need: int):
    """``samples`` repeated up to at least ``need`` (a handful of scans would otherwise time
    the workers' start at every epoch)."""
    if not samples:
        raise SystemExit("no scans to time in the given --sequences")
    return list(samples) * -(-need // len(samples))


def probe_spec(dataset_type, samples, channels, **kw) -> list[dict]:
    """Normalisation statistics of the first 8 of ``samples``, read by ``dataset_type``."""
    probe = dataset_type(samples[:8], channels, None, **kw)
    return compute_stats((probe.raw(i)[0] for i in range(len(probe))), channels)


def loaders(args):
    """``(name, dataset)`` of each loader the arguments ask for, with normalisation statistics
    from their first 8 scans."""
    channels = INPUT_SETS[args.inputs]
    need = args.batch_size * (args.batches + 8)
    out = []
    if args.data:
        m = Manifest.read(args.data)
        # Scans without labels (e.g. unlabelled real ones) are timed with their layers only.
        samples = m.samples(args.sequences, "sparse") or m.samples(args.sequences, None)
        spec = probe_spec(GridDataset, samples, channels)
        out.append((f"format={m.ext}", GridDataset(repeated(samples, need), channels, spec, augment=True,
                                                   crop=args.crop)))
    if args.points:
        from .points import PointAugment, PointDataset, scan_samples

        samples = scan_samples(args.points, args.sequences, labelled=False)
        common = dict(mode=args.mode, height_offset=args.height_offset, label_map=args.label_config)
        spec = probe_spec(PointDataset, samples, channels, **common)
        ds = PointDataset(repeated(samples, need), channels, spec, augment=True, crop=args.crop,
                          points=PointAugment.of(args),
                          grid_augment=args.grid_augment, **common)
        ds.prepare()
        out.append((f"format=points mode={args.mode} rotate={args.rotate:g} mirror={int(args.mirror)} "
                    f"keep_rings={args.keep_rings}", ds))
    if not out:
        raise SystemExit("give --data DS, --points ROOT or both")
    return out


def samples_per_s(ds, workers: int, batch_size: int, batches: int) -> float:
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=workers,
                                         pin_memory=torch.cuda.is_available(), drop_last=True,
                                         prefetch_factor=4 if workers else None, persistent_workers=workers > 0)
    it = iter(loader)
    next(it)  # start-up: workers fork, first batch
    t = time.perf_counter()
    n = 0
    for _ in range(batches):
        try:
            x, _ = next(it)
        except StopIteration:
            it = iter(loader)
            x, _ = next(it)
        n += x.shape[0]
    dt = time.perf_counter() - t
    del it, loader
    return n / dt


def bench_loader(args) -> None:
    sources = loaders(args)
    for workers in args.workers or [default_workers()]:
        for name, ds in sources:
            rate = samples_per_s(ds, workers, args.batch_size, args.batches)
            print(f"loader workers={workers} batch={args.batch_size} {name} "
                  f"crop={'x'.join(map(str, args.crop)) if args.crop else 'none'} samples_per_s={rate:.1f}",
                  flush=True)
