# Where runs write. Relative paths resolve against the directory you launch from (Hydra does not
# change the working directory: hydra.job.chdir=false). Override with paths.output_dir=/abs/path
# or the GRASPNET2_OUTPUT_DIR environment variable.
output_dir: ${oc.env:GRASPNET2_OUTPUT_DIR,outputs}
# the repository root (shipped models/ and examples/), wherever you launch from
root_dir: ${repo_root:}
