"""The application layer: one take = generate -> retarget -> bake -> check -> highlight.

Uses bpy but no UI: the operators (operators/) and the batch script (scripts/signgen_batch.py)
both call it. `app/blender/` holds the bpy edges (rig reader, baking, actions, the default
character, rig files, the rig-layer KALS check, render, preview, highlights)."""
