"""What every bench shares: its command line (precision, device) and one-thread torch."""

from __future__ import annotations

import argparse

import torch


def parser(doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    p.add_argument("--device", default="cpu", help="cpu | cuda")
    return p


def one_core() -> None:
    """One torch thread, subnormals flushed (as the Trainer does)."""
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
