# The embedded default: pybullet_data's 1000 procedurally generated random_urdfs objects
# (they ship inside the pybullet wheel). Meshes are merged into one watertight solid.
_target_: graspnet2.objects.RandomUrdfsConfig   # its settings; .object_set() lists and loads
limit: null   # plan only the first `limit` objects (after `start`)
start: 0
ids: null     # or an explicit list of integer ids, e.g. [0, 5, 17]
# These procedural shapes have no true size (the URDF's 0.015 scale is arbitrary; at it 41 % are
# wider than the paper's 60 mm opening on every axis). Each object is rescaled at load time so
# that its smallest width is a seeded draw in [min_fraction, max_fraction] x the gripper's
# opening (docs/objects.md has the before/after table). null keeps the URDF scale.
size_fit:
  max_opening_m: ${gripper.max_opening_m}
  min_fraction: 0.3
  max_fraction: 0.9
  seed: 0
