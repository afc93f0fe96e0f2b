"""Evaluation of reconstructions against ground truth (ns-eval-mesh)."""
