# Any folder laid out as meshes/NAME.obj (+ optional collision/NAME.obj convex pieces),
# e.g. a YCB copy: objects=mesh_folder objects.root=/path/to/ycb. Meshes must be metres;
# set objects.scale=0.001 for millimetre files.
_target_: graspnet2.objects.MeshFolderConfig   # its settings; .object_set() lists and loads
root: ???
limit: null
scale: 1.0
# real sizes are kept; give {max_opening_m: ${gripper.max_opening_m}, min_fraction: 0.3,
# max_fraction: 0.9, seed: 0} to rescale each object to fit the gripper instead
size_fit: null
