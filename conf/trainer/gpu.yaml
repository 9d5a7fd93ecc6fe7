# One CUDA GPU: `trainer=gpu` (conf/experiment/release_gpu.yaml, docs/training.md). float32 as
# on the CPU (the fast training path's maths; bf16-mixed is a different computation). The
# neighbourhood indices come from the DataLoader workers (precompute_neighbourhoods), so the GPU
# only gathers and multiplies; give the workers the machine's cores (data.config.num_workers).
defaults:
  - cpu
accelerator: gpu
devices: 1
precision: 32-true
