# The LightningModule's loss and optimiser (graspnet2.lit.GraspLitModule, docs/training.md).
# pipelines/train.py instantiates it with net = the model group's network (and net_config = its
# values, which a checkpoint rebuilds the network from); `loss`, `optimizer` and `scheduler`
# become graspnet2.losses.LossConfig and graspnet2.lit.OptimizerConfig / SchedulerConfig (the
# parameters' types; unknown keys are errors, named with the valid ones).
_target_: graspnet2.lit.GraspLitModule

loss:
  # "bce": binary cross-entropy from the logits (default: calibrated probabilities, same
  # accuracy); "squared_ll": eq. 6 as printed, (L ln P + (1 - L) ln(1 - P))^2 (docs/training.md)
  category_loss: bce
  # "points": divide each term by M, the number of input points (paper); "mask": by the sum of
  # the term's mask over the batch, at least mask_floor (Contact-GraspNet)
  normalization: points
  mask_floor: 1.0
  # clamp of P in squared_ll: P in [eps, 1 - eps]
  eps: 1.0e-6
  # weight of positive points in the category term (paper: 1); raise it when positives are rare
  category_pos_weight: 1.0
  # the rotation term of a bin head (model=bins): "bce", each of the K bins a yes/no label, or
  # "valid_mass", -log of the softmax probability of the valid bins together (what picking
  # the best bin at inference needs); the regression head (model=paper) ignores it
  rotation_bins_loss: bce
  # eq. 9 sums the four terms with weight 1
  weights:
    score: 1.0
    category: 1.0
    normal: 1.0
    rotation: 1.0

optimizer:
  # "sgd" (paper), "adam" (L2 added to the gradient) or "adamw" (decoupled decay)
  name: sgd
  # paper V: fixed learning rate 1e-4, momentum 0.9
  lr: 1.0e-4
  momentum: 0.9
  # the paper prints "2^-5"; read as 2e-5. 2^-5 = 0.03125 puts an L2 penalty of 80 on the
  # paper network at initialisation (its loss is ~0.85); at the decay of a 100-epoch run it
  # shrank a tiny GraspNet's weights 7x and raised its validation loss 5 %, while 2e-5 matched
  # no decay (measurements in docs/training.md)
  weight_decay: 2.0e-5
  # Adam / AdamW only
  betas: [0.9, 0.999]
  # SGD only
  nesterov: false

# null: a fixed learning rate as in the paper; or a graspnet2.lit.SchedulerConfig mapping, e.g.
# {name: cosine, interval: epoch} (t_max defaults to the whole run) or
# {name: step, step_size: 30, gamma: 0.1}
scheduler: null

# category probability above which a point counts as a grasp point in the metrics
category_threshold: 0.5

# self-distillation of the symmetry-averaged answer (graspnet2.lit.DistillConfig,
# docs/model_card.md): a frozen teacher's answer averaged over `passes` turned copies of each
# batch becomes a soft target of the rotation bins, weighted by `weight` (0: off)
distill:
  weight: 0.0
  teacher_checkpoint: null
  passes: 4
  min_teacher_prob: 0.05
