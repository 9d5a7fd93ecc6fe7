# random_urdfs objects never used for training (the release model trained on ids 0-239):
# the default novel set of clutter removal (evaluate.py). Any folder of meshes works instead:
# objects=mesh_folder objects.root=/path/to/meshes
_target_: graspnet2.objects.RandomUrdfsConfig
start: 500
limit: 200
ids: null
# rescaled like the training objects (conf/objects/random_urdfs.yaml)
size_fit:
  max_opening_m: ${gripper.max_opening_m}
  min_fraction: 0.3
  max_fraction: 0.9
  seed: 0
