# Data generation (datagen/generate.py). Order of the defaults list: config groups first, then
# this file's own values (_self_); `+experiment=NAME` files (conf/experiment/) are applied last.
defaults:
  - paths: default
  - gripper: paper
  - objects: random_urdfs
  - labelling: dense   # label generation (labelling=paper: the paper's IV.A constants)
  - scene: default     # with label transfer (scene=paper: the paper's labels only)
  - camera: default
  - _self_

# which stage to run: "objects" = single-object grasp planning (paper IV.A),
# "scenes" = multi-object scene samples (Algorithm 1; needs the objects stage's databases)
stage: objects
# base seed; each object's generator is seeded from (seed, object name), so a run is
# reproducible whatever the worker count or shard split
seed: 0
# run name: outputs go under ${paths.output_dir}/${run_name}/
run_name: quickstart
# worker processes on this machine; 0 = all available cores
num_workers: 0
# split of the object list for multirun / cluster jobs: this job plans names[index::count]
shard:
  index: 0
  count: 1
# re-plan objects whose database already exists (default: resume, skipping them)
overwrite: false
# write an .rrd of the first `rrd_objects` planned objects next to the databases (0 = none)
rrd_objects: 10

objects_dir: ${paths.output_dir}/${run_name}/objects

# stage=scenes: scenes to generate (each gives camera.cameras_per_scene samples), grouped into
# shards of `scenes_per_shard` scenes; a shard is the unit of parallel work and of resuming
num_scenes: 20
scenes_per_shard: 10
dataset_dir: ${paths.output_dir}/${run_name}/dataset
# write an .rrd of the first `rrd_samples` samples of the run (0 = none)
rrd_samples: 5

hydra:
  run:
    dir: ${paths.output_dir}/${run_name}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.output_dir}/${run_name}/hydra_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
