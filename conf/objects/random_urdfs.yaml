# The embedded default: pybullet_data's 1000 procedurally generated random_urdfs objects
# (they ship inside the pybullet wheel). Meshes are merged into one watertight solid.
kind: random_urdfs
limit: null   # plan only the first `limit` objects (after `start`)
start: 0
ids: null     # or an explicit list of integer ids, e.g. [0, 5, 17]
