"""bpy operators (`signgen.*`): thin classes that read the panel, call app/ and show the result."""
