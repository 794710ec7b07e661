"""The bpy edges: everything that reads or writes Blender data for a take."""
