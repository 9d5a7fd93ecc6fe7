# No classifier stage: the network's grasps in the predictor's own order (rank_by), all of them.
classifier_checkpoint: null
