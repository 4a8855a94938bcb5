"""Accuracy of surface matching and variance on the scene catalogue (figures for the notes).

Run: ``.venv/bin/python benchmarks/bench_accuracy.py [scene ...]``. Prints AEE,
outlier percentages (above 0.5 and 3 px per dt) and angular error of a global
and a dense flow per scene and method, with the time each estimate took.
"""

import sys

from tsmsim.experiments.accuracy import main

if __name__ == "__main__":
    main(sys.argv[1:] or None)
