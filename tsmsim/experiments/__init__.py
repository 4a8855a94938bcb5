"""tsmsim.experiments: library functions that return the project's tables.

- :mod:`~tsmsim.experiments.cases`: a scene's events of one window with their truth and mask, per noise setting;
- :mod:`~tsmsim.experiments.scene_sets`: the catalogue and the project's own held-out scenes;
- :mod:`~tsmsim.experiments.accuracy`: global and dense accuracy of both losses (``benchmarks/bench_accuracy.py``);
- :mod:`~tsmsim.experiments.comparison`: methods against each other and frame TV-L1, with and without noise
  (``benchmarks/bench_compare.py``);
- :mod:`~tsmsim.experiments.denoising`: what the background-activity filter keeps (``benchmarks/bench_denoise.py``);
- :mod:`~tsmsim.experiments.report`: the measured-results document, docs/results.md (``tsmsim report``).
"""
