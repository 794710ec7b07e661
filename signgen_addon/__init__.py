"""The Blender layer: properties, panels, preferences and registration helpers."""
