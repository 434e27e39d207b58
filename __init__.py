"""VolRay as a Blender extension: the repository root is the extension root, so Blender imports
this file as ``bl_ext.<repo>.volray``. Everything lives in addon/; this file only hands over,
lazily, so that importing the folder as a package (pytest does) never pulls in bpy."""


def register() -> None:
    from .addon import register as register_addon

    register_addon()


def unregister() -> None:
    from .addon import unregister as unregister_addon

    unregister_addon()
