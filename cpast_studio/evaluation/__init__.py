"""Evaluation of reconstructions against ground truth (ns-eval-mesh)."""

from cpast_studio.evaluation.mesh_metrics import evaluate_meshes, load_mesh, read_scene_width, threshold_auc

__all__ = ["evaluate_meshes", "load_mesh", "read_scene_width", "threshold_auc"]
