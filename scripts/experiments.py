#!/usr/bin/env python
"""The two experiments of §6: render, track (mht and single), evaluate; prints the summary JSON.

    python scripts/experiments.py body|arm --out DIR [--frames N] [--methods mht,single] [--seed 0]

The same as ``torchtrack experiment``; see ``torchtrack.data.experiments`` for the sequences.
"""
import sys

from torchtrack.cli import main

if __name__ == "__main__":
    sys.exit(main(["experiment", *sys.argv[1:]]))
