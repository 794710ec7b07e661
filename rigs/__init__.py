"""Pure rig math: the rig model, rig presets (data files) and detection, the IK retarget
solver. bpy-free; the Blender side (reading armatures, baking) is in app/blender/."""
