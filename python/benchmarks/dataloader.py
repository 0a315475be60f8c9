"""Streamed samples/s into a PyTorch DataLoader (synth.torch.SyntheticDataset, all outputs as
arrays, no disk) against `synth generate` writing the same samples as files, on this machine.

    python3 python/benchmarks/dataloader.py --synth target/release/synth --n 150

Runs are paired and alternate (CLI, DataLoader, CLI, ...); each is a whole run from process
start (the DataLoader's includes starting its workers and opening their devices). Prints the
median rate of each, their ratio and the peak RSS of the DataLoader's workers (the largest,
from the kernel's accounting of waited-for children). docs/python.md records the results.
"""

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time


def cli_run(synth_bin, n, size, seed, category):
    out = tempfile.mkdtemp(prefix="synth-bench-")
    shutil.rmtree(out)
    start = time.perf_counter()
    subprocess.run(
        [synth_bin, "generate", "--category", category, "--n", str(n), "--size", size,
         "--seed", str(seed), "--out", out, "--quiet"],
        check=True,
        env={**os.environ, "NODEVICE_SELECT": "1"},
    )
    elapsed = time.perf_counter() - start
    shutil.rmtree(out)
    return n / elapsed


def loader_run(n, size, seed, category, workers, start_method, threads=None):
    """One DataLoader epoch in a fresh interpreter; returns (samples/s, worker peak RSS MiB)."""
    code = f"""
import resource, time, sys
start = time.perf_counter()
import torch
from synth.torch import SyntheticDataset
ds = SyntheticDataset({n}, category={category!r}, size={size!r}, seed={seed}, threads={threads!r})
loader = torch.utils.data.DataLoader(ds, batch_size=None, num_workers={workers},
                                     multiprocessing_context={start_method!r})
count = 0
for item in loader:
    assert item["rgb"].shape[-1] == 3
    count += 1
elapsed = time.perf_counter() - start
del loader
assert count == {n}, count
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(count / elapsed, rss)
"""
    result = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True,
        env={**os.environ, "NODEVICE_SELECT": "1"},
    )
    rate, rss = result.stdout.split()
    return float(rate), float(rss)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth", required=True, help="the synth binary (a release build)")
    parser.add_argument("--n", type=int, default=150)
    parser.add_argument("--size", default="512x512")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--category", default="chair")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--start-method", default="fork")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--worker-threads", type=int, default=None,
                        help="each worker's assembling threads (default: its share of the cores)")
    args = parser.parse_args()
    cli_rates, loader_rates, rss = [], [], []
    for pair in range(args.pairs):
        cli_rates.append(cli_run(args.synth, args.n, args.size, args.seed, args.category))
        rate, peak = loader_run(args.n, args.size, args.seed, args.category, args.workers,
                                args.start_method, args.worker_threads)
        loader_rates.append(rate)
        rss.append(peak)
        print(f"pair {pair}: cli {cli_rates[-1]:.2f} samples/s, dataloader {rate:.2f} "
              f"samples/s, worker peak RSS {peak:.0f} MiB", flush=True)
    cli, loader = statistics.median(cli_rates), statistics.median(loader_rates)
    ratios = [b / a for a, b in zip(cli_rates, loader_rates)]
    print(f"median: cli {cli:.2f} samples/s, dataloader {loader:.2f} samples/s, "
          f"dataloader / cli {statistics.median(ratios):.2f} (pairs {min(ratios):.2f} to "
          f"{max(ratios):.2f}); worker peak RSS {max(rss):.0f} MiB; load average "
          f"{os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
