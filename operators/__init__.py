"""bpy operators (`signgen.*`): thin wrappers that turn core/model/rigs results into scene changes."""
