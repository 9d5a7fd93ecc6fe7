"""Every matplotlib figure of the project (PNG files), one module per subject.

* :mod:`.labels`: the datagen figures, an object's grasps (paper Fig. 2) and labelled scene
  clouds (paper Fig. 3);
* :mod:`.prediction`: a prediction's top and side views (``predict.py``'s ``predict.png``);
* :mod:`.evaluation`: precision-recall curves, clutter-removal bars and the sampling curves
  (Fig. 6);
* :mod:`.levels`: recall at high precision per planner and judge, pooled and averaged over
  views, and against the grasps kept per view (the Fig. 6 a analogue).

The figures are drawn on matplotlib's object API with the Agg canvas (:func:`new_figure`), never
pyplot: no global backend switch and no figure registry, so plotting is safe in worker
processes and leaves nothing open. matplotlib is imported when a figure is drawn, not when this
package is imported. Evaluation results come in as the records eval/ builds (duck-typed: vis and
eval sit side by side in one layer and do not import each other); the pipelines hand them over.
"""

from graspnet2.vis.plots.canvas import new_figure, save_figure
from graspnet2.vis.plots.evaluation import plot_clutter, plot_pr_curves, plot_sampling_curves
from graspnet2.vis.plots.labels import display_source, plot_object_grasps, plot_scene_samples
from graspnet2.vis.plots.levels import JUDGE_TITLES, plot_levels
from graspnet2.vis.plots.prediction import write_prediction_png

__all__ = [
    "JUDGE_TITLES",
    "display_source",
    "new_figure",
    "plot_clutter",
    "plot_levels",
    "plot_object_grasps",
    "plot_pr_curves",
    "plot_sampling_curves",
    "plot_scene_samples",
    "save_figure",
    "write_prediction_png",
]
