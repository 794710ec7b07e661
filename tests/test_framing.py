"""The preview camera frames the character (app.blender.framing): measured on Workbench renders
with a transparent film (the character's pixels are the ones with alpha), and by projecting
points through Blender's own camera (`world_to_camera_view`), on a Mixamo-style 0.01-scaled
armature beside an unrelated far-away mesh, on a rig without a mesh, on the shared MPFB rigs
in their rest poses and on a signed take of the default character."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from bpy_extras.object_utils import world_to_camera_view  # noqa: E402
from mathutils import Matrix, Vector  # noqa: E402

from signgen.app import keypoints  # noqa: E402
from signgen.app import take as pipeline  # noqa: E402
from signgen.app.blender import framing, render  # noqa: E402

pytestmark = pytest.mark.bpy
RES = (160, 120)
MARGIN = 1.08  # frame_upper_body's default: the limiting side spans 1 / 1.08 = 0.926


def _rig() -> bpy.types.Object:
    return max((o for o in bpy.data.objects if o.type == 'ARMATURE'),
               key=lambda o: len(o.data.bones))


def _frame(rig, frames=None) -> bpy.types.Object:
    scene = bpy.context.scene
    render.setup_render(scene, "workbench", RES)
    match = pipeline.match_rig(rig, "AUTO")
    return render.frame_upper_body(scene, rig, match.bone_map, frames or [scene.frame_current])


def coverage(path: Path, frame: int | None = None) -> dict:
    """Render the scene camera's view with a transparent film; where the character is."""
    scene = bpy.context.scene
    if frame is not None:
        scene.frame_set(frame)
    scene.render.film_transparent = True
    settings = scene.render.image_settings
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = 'IMAGE'
    settings.file_format, settings.color_mode = 'PNG', 'RGBA'
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    try:
        w, h = image.size
        alpha = np.array(image.pixels[:], dtype=np.float32).reshape(h, w, 4)[..., 3] > 0.5
    finally:
        bpy.data.images.remove(image)
    ys, xs = np.nonzero(alpha)  # row 0 is the bottom
    return {"share": float(alpha.mean()), "left": xs.min() / w, "right": (xs.max() + 1) / w,
            "bottom": ys.min() / h, "top": (ys.max() + 1) / h}


def _projected(camera, points) -> np.ndarray:
    scene = bpy.context.scene
    return np.array([tuple(world_to_camera_view(scene, camera, Vector(p)))[:2] for p in points])


def _assert_frames_upper_body(cov: dict, label: str) -> None:
    print(f"coverage {label}: {cov}")  # the figures quoted in the notes (pytest -s)
    width, height = cov["right"] - cov["left"], cov["top"] - cov["bottom"]
    # the limiting side is filled to 1 / margin = 0.926 (measured 0.919-0.925 at 160 px),
    # the head and both sides in view (the legs may leave at the bottom: upper body)
    assert 0.90 <= max(width, height) <= 0.95, (label, cov)
    assert cov["left"] > 0.0 and cov["right"] < 1.0 and cov["top"] < 1.0, (label, cov)
    assert cov["share"] > 0.12, (label, cov)  # a body, not a dot (measured 0.14-0.23)


def _mixamo_scaled(shared_rigs: Path) -> bpy.types.Object:
    """mpfb_mixamo.glb turned into what Mixamo / three.js exports look like: bones and mesh in
    centimetres under an armature object scaled 0.01 (the same 1.8 m character in the world)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_mixamo.glb"))
    rig = _rig()
    meshes = [o for o in bpy.data.objects if o.type == 'MESH' and o.parent == rig]
    assert [m.name for m in meshes] == ["Human"]  # the file's Icosphere is not the character
    before = {m.name: np.array([m.matrix_world @ v.co for v in list(m.data.vertices)[::50]])
              for m in meshes}
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode='EDIT')
    for bone in rig.data.edit_bones:
        bone.head, bone.tail = bone.head * 100, bone.tail * 100
    bpy.ops.object.mode_set(mode='OBJECT')
    for mesh in meshes:
        local = mesh.matrix_parent_inverse @ mesh.matrix_basis
        mesh.data.transform(local)  # vertices into armature space ...
        mesh.matrix_parent_inverse, mesh.matrix_basis = Matrix(), Matrix()
        mesh.data.transform(Matrix.Scale(100.0, 4))  # ... in centimetres
    rig.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.update()
    for mesh in meshes:  # the character did not move or change size in the world
        after = np.array([mesh.matrix_world @ v.co for v in list(mesh.data.vertices)[::50]])
        np.testing.assert_allclose(after, before[mesh.name], atol=1e-4)
    return rig


def test_scaled_armature_beside_a_far_mesh(shared_rigs, tmp_path):
    rig = _mixamo_scaled(shared_rigs)
    bpy.ops.mesh.primitive_ico_sphere_add(radius=2.0, location=(40.0, 25.0, 3.0))
    sphere = bpy.context.active_object
    scene = bpy.context.scene
    assert [m.name for m in framing.character_meshes(scene, rig)] == ["Human"]
    camera = _frame(rig)
    assert camera.data.type == 'PERSP' and scene.camera == camera
    cov = coverage(tmp_path / "scaled.png")
    _assert_frames_upper_body(cov, "0.01-scaled mixamo")
    assert np.any(np.abs(_projected(camera, [sphere.location]) - 0.5) > 0.5)  # not in view
    # upper body: the head is in the frame, the feet are below it
    match = pipeline.match_rig(rig, "AUTO")
    head = rig.matrix_world @ rig.pose.bones[match.bone_map["head"]].tail
    foot = rig.matrix_world @ rig.pose.bones["mixamorig:LeftFoot"].head
    (hx, hy), (_fx, fy) = _projected(camera, [head, foot])
    assert 0 < hx < 1 and 0 < hy < 1 and fy < 0


def test_rig_without_a_mesh_frames_its_bones(shared_rigs):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(shared_rigs / "mpfb_game_engine.glb"))
    for obj in [o for o in bpy.data.objects if o.type == 'MESH']:
        bpy.data.objects.remove(obj)
    rig = _rig()
    scene = bpy.context.scene
    points, source = framing.framing_points(scene, rig, pipeline.match_rig(rig).bone_map, [1])
    assert source == "bones"
    camera = _frame(rig)
    match = pipeline.match_rig(rig)
    names = [match.bone_map[r] for r in ("head", "left_hand", "right_hand", "left_upper_arm",
                                         "right_upper_arm")]
    ends = [rig.matrix_world @ getattr(rig.pose.bones[n], e) for n in names
            for e in ("head", "tail")]
    xy = _projected(camera, ends)
    assert np.all((xy > 0.02) & (xy < 0.98)), xy  # head, arms and hands in view
    # every bone end of the head, arms, hands and fingers: in view, filling the frame (the
    # fit adds 0.15 shoulder widths around bones, so a little less than 1 / margin)
    fingers = [pb for pb in rig.pose.bones if pb.name.endswith(("_l", "_r")) and any(
        f in pb.name for f in ("thumb", "index", "middle", "ring", "pinky"))]
    xy = np.concatenate([xy, _projected(camera, [rig.matrix_world @ pb.tail for pb in fingers])])
    assert np.all((xy > 0.0) & (xy < 1.0))
    span = xy.max(axis=0) - xy.min(axis=0)
    assert span.max() >= 0.80, span


@pytest.mark.parametrize("name", ["mpfb_game_engine.glb", "mpfb_game_engine_tpose.glb",
                                  "mpfb_mixamo.glb", "mpfb_openpose.glb", "mpfb_rigify.blend"])
def test_shared_rigs_in_rest_pose(shared_rigs, tmp_path, name):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if name.endswith(".blend"):
        bpy.ops.wm.open_mainfile(filepath=str(shared_rigs / name), load_ui=False)
    else:
        bpy.ops.import_scene.gltf(filepath=str(shared_rigs / name))
    rig = _rig()
    _frame(rig)
    _assert_frames_upper_body(coverage(tmp_path / f"{name}.png"), name)


def test_signed_take_keeps_the_hands_in_view(addon, tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.signgen.add_default_character()
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    rig = bpy.data.objects["SignGen Character"]
    seq, _ = keypoints.generate_keypoints("und nun die wettervorhersage für morgen. #Anna")
    take = pipeline.retarget_and_bake(bpy.context, rig, seq, pipeline.TakeOptions(
        highlight_spheres=True))
    frames = list(range(take.frame_start, take.frame_end + 1, 16))
    meshes = framing.character_meshes(scene, rig)
    assert meshes and not [m for m in meshes if m.name.startswith("SignGen KALS")]
    camera = _frame(rig, frames)
    hands = [take.match.bone_map[r] for r in ("left_hand", "right_hand")]
    covs = []
    for frame in frames:
        scene.frame_set(frame)
        xy = _projected(camera, [rig.matrix_world @ rig.pose.bones[h].tail for h in hands])
        assert np.all((xy > 0) & (xy < 1)), (frame, xy)
        cov = coverage(tmp_path / f"take_{frame}.png")
        assert cov["left"] > 0 and cov["right"] < 1 and cov["top"] < 1, (frame, cov)
        covs.append(cov)
    # over the take (the framing's union): the sides are 1 / margin apart, or the top is near
    # (1 + 1 / margin) / 2 = 0.963 with the bottom edge inside the body (legs leave the frame);
    # measured: union width 0.462, top 0.942 (perspective: the head is farther than the hands)
    width = max(c["right"] for c in covs) - min(c["left"] for c in covs)
    top = max(c["top"] for c in covs)
    print(f"coverage take: union width {width:.3f}, top {top:.3f}, "
          f"shares {[round(c['share'], 3) for c in covs]}")
    assert 0.90 <= width <= 0.95 or 0.92 <= top <= 0.98, (width, top)
