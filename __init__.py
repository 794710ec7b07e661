"""SignGen: typed sentences to sign-language animation on your own 3D character.

Blender imports the repository root as this package (extension id `signgen`). Only
`register`/`unregister` touch bpy, and they import the Blender layer lazily, so the bpy-free
parts (`core`, `model`, the pure-math parts of `rigs`) import in plain Python too.
"""


def register() -> None:
    from .signgen_addon import registration
    registration.register()


def unregister() -> None:
    from .signgen_addon import registration
    registration.unregister()
