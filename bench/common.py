"""What every bench shares: its command line (precision, device) and one-thread torch."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch


def parser(doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    p.add_argument("--device", default="cpu", help="cpu | cuda")
    return p


def timed_args(doc: str) -> tuple[argparse.Namespace, torch.device]:
    """The timed benches' command line (precision, device, --seconds), parsed, on one core."""
    p = parser(doc)
    p.add_argument("--seconds", type=float, default=5.0, help="timing window per variant")
    args = p.parse_args()
    one_core()
    return args, torch.device(args.device)


def per_second(step: Callable[[], None], seconds: float, device: torch.device) -> float:
    """Calls of `step` a second over a window of `seconds`, after a warm-up of 30 calls."""
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    for _ in range(30):
        step()
    sync()
    count, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            step()
        count += 10
        sync()
    return count / (time.perf_counter() - t0)


def one_core() -> None:
    """One torch thread, subnormals flushed (as the Trainer does)."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
