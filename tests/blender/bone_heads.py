"""Reads BVH files with Blender's own importer and writes each bone's head in world space.

Run headless: blender -b --factory-startup --python-exit-code 1 -P bone_heads.py -- OUT.json
FRAMES FILE.bvh [FILE.bvh ...], FRAMES comma-separated 0-based BVH frames. OUT.json maps each
file to {bone: [[x, y, z] for each frame]} in the file's units and axes: the importer's axis
conversion is the identity (forward Y, up Z, Blender's own) and its scale 1, and the file's
frame 0 is Blender's frame 1 (frame_start=1). This is an independent reader for pairlift's BVH
tests: Blender's, as users open the files.
"""

import builtins
import json
import sys

import bpy

# The add-on opens files with mode "rU", which Python 3.11 refuses: drop the "U".
_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):
    if isinstance(mode, str):
        mode = mode.replace("U", "")
    return _open(file, mode, *args, **kwargs)


builtins.open = _open_without_u

argv = sys.argv[sys.argv.index("--") + 1 :]
out_path, frames, files = argv[0], [int(f) for f in argv[1].split(",")], argv[2:]
result = {}
for path in files:
    bpy.ops.object.select_all(action="DESELECT")
    before = set(bpy.data.objects)
    bpy.ops.import_anim.bvh(
        filepath=path,
        axis_forward="Y",
        axis_up="Z",
        global_scale=1.0,
        frame_start=1,
        use_fps_scale=False,
        update_scene_fps=False,
        update_scene_duration=True,
        rotate_mode="NATIVE",
    )
    (arm,) = [o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"]
    heads = {b.name: [] for b in arm.pose.bones}
    for f in frames:
        bpy.context.scene.frame_set(f + 1)
        bpy.context.view_layer.update()
        for b in arm.pose.bones:
            heads[b.name].append(list(arm.matrix_world @ b.head))
    result[path] = heads
    arm.hide_set(True)

with _open(out_path, "w") as f:
    json.dump(result, f)
print(f"bone_heads: {len(files)} files, {len(frames)} frames each -> {out_path}")
