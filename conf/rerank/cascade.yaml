# The classifier stage of the two-stage planner (graspnet2.baselines.cascade.RerankConfig,
# GraspReranker; docs/baselines.md, "Cascade"): the predictor's first top_k grasps re-ordered by
# P_classifier ** classifier_weight x their own key (rank_key, else score). The classifier is a
# PointNet on the points in and 2 cm around each grasp's closing region, trained on the
# network's own first 32 grasps per view labelled by the analytic check
# (+experiment=cascade_classifier). One group, so that predict.py (`rerank`) and
# evaluate.py (grasp_planner=cascade, `grasp_planner.rerank`) judge with the same stage.
# The weight, 16 (nearly the classifier alone), ties with 8 on the validation views.
classifier_checkpoint: ${paths.root_dir}/models/baselines/cascade_classifier.ckpt
top_k: 32
classifier_weight: 16.0
