"""Accuracy of the video route against exact ground truth, in Blender.

    .venv/bin/python scripts/measure_video_route.py [--rig FILE] [--keypoints FILE]
        [--sequence 0] [--frames 57] [--start 0] [--out DIR] [--json OUT]

1. SignGen's own CC0 character (default ../shared/rigs/mpfb_game_engine.glb) is retargeted
   onto real keypoints (default: PHOENIX14T dev sentence 0) and posed frame by frame.
2. Each frame is rendered with Workbench at 640x480 through an orthographic camera that frames
   the head, arm and hand bones (`measurement_camera`) on black; the PNG frames are encoded to
   an .mp4 with cv2.VideoWriter (mp4v).
3. The video importer (core.io.video.read_video, MediaPipe Holistic) reads the .mp4 back.
4. Ground truth = the rig's own posed joints (shoulder/elbow = arm bone heads, wrist = hand
   bone head, finger joints = finger bone heads, tips = the last bone's end) projected by the
   same camera. The importer only sees the image plane (MediaPipe depth is in another unit),
   so both skeletons are compared in the image plane, each normalised the same way: neck =
   mid-shoulders at the origin in every frame, the clip's median 2-D shoulder width = 1.
   Error = 2-D distance in shoulder widths per joint group: body (shoulders, elbows), wrists,
   fingertips, all hand points; over the frames where the importer found the part.
5. Hand detection rate per hand, and the same errors after retargeting the recovered skeleton
   back onto the rig (its posed joints projected again): the whole route video -> rig.
The last line printed is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import signgen_bootstrap  # noqa: E402

signgen_bootstrap.load_package()

import bpy  # noqa: E402

from signgen.app.blender.blender_rig import rig_from_armature  # noqa: E402
from signgen.app.blender.render import setup_render  # noqa: E402
from signgen.app.blender.rig_files import load_rig_scene  # noqa: E402
from signgen.core.io import load_keypoints  # noqa: E402
from signgen.core.io.video import read_video  # noqa: E402
from signgen.core.sequence import KeypointSequence  # noqa: E402
from signgen.core.skeleton import (ARM_JOINTS, FINGER_CHAINS, FINGERS, HAND_START,  # noqa: E402
                                   L_SHOULDER, NUM_JOINTS, R_SHOULDER, SIDES)
from signgen.rigs.presets import detect_preset  # noqa: E402
from signgen.rigs.solver import retarget  # noqa: E402

DATA = signgen_bootstrap.SHARED / "data"
DEFAULT_RIG = signgen_bootstrap.SHARED / "rigs" / "mpfb_game_engine.glb"
DEFAULT_KEYPOINTS = DATA / "phoenix14t_pt50" / "dev.skels"
RESOLUTION = (640, 480)
TIPS = [HAND_START[s] + FINGER_CHAINS[f][-1] for s in SIDES for f in FINGERS]
GROUPS = {"body": [R_SHOULDER, R_SHOULDER + 1, L_SHOULDER, L_SHOULDER + 1],
          "wrists": [ARM_JOINTS["left"][2], ARM_JOINTS["right"][2]],
          "fingertips": TIPS,
          "hand_points": [HAND_START[s] + k for s in SIDES for k in range(1, 21)]}


class Posed:
    """A rig, its preset mapping, and how to pose it and read its joints per frame."""

    def __init__(self, obj: Any):
        self.obj = obj
        self.rig = rig_from_armature(obj)
        detection = detect_preset(self.rig)
        if detection.preset is None:
            raise SystemExit(detection.message)
        self.detection = detection
        self.mapped = detection.mapped

    def retarget(self, seq: KeypointSequence) -> Any:
        return retarget(seq, self.rig, self.mapped,
                        bone_properties=self.detection.preset.set_properties)

    def apply(self, result: Any, t: int) -> None:
        for bone, props in result.bone_properties.items():
            for key, value in props.items():
                self.obj.pose.bones[bone][key] = value
        for name, quats in result.rotations.items():
            pb = self.obj.pose.bones[name]
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = quats[t]
            if name in result.locations:
                pb.location = result.locations[name][t]
        bpy.context.view_layer.update()

    def joints_world(self) -> tuple[np.ndarray, np.ndarray]:
        """(50, 3) world positions of the joints the rig has, and (50,) which it has."""
        out = np.zeros((NUM_JOINTS, 3))
        have = np.zeros(NUM_JOINTS, dtype=bool)
        world = np.array(self.obj.matrix_world)
        m = self.mapped

        def head(role: str) -> np.ndarray | None:
            bone = m.get(role)
            if bone is None:
                return None
            return (world @ np.append(np.array(self.obj.pose.bones[bone].head), 1.0))[:3]

        def end(role: str, nxt: str | None) -> np.ndarray | None:
            bone = m.get(role)
            if bone is None:
                return None
            rest = self.rig.bones[bone].matrix
            tail = self.rig.effective_end(bone, m.get(nxt) if nxt else None)
            local = np.linalg.inv(rest) @ np.append(tail, 1.0)
            return (world @ np.array(self.obj.pose.bones[bone].matrix) @ local)[:3]

        for side in SIDES:
            s, e, w = ARM_JOINTS[side]
            for joint, role in ((s, f"{side}_upper_arm"), (e, f"{side}_forearm"),
                                (w, f"{side}_hand")):
                p = head(role)
                if p is not None:
                    out[joint], have[joint] = p, True
            root = HAND_START[side]
            if have[w]:
                out[root], have[root] = out[w], True
            for finger in FINGERS:
                chain = FINGER_CHAINS[finger]
                # role k's bone runs from point k to k+1 of [root, *chain]: its head is
                # chain[k-1]; a rig without tip bones (role 4) ends its last bone at the tip
                for k in range(1, 5):
                    p = head(f"{side}_{finger}_{k}")
                    if p is not None:
                        out[root + chain[k - 1]], have[root + chain[k - 1]] = p, True
                last = f"{side}_{finger}_3"
                if f"{side}_{finger}_4" not in m and last in m:
                    out[root + chain[3]], have[root + chain[3]] = end(last, None), True
        return out, have


# Roles whose bones bound the signing space the measurement camera frames.
_FRAMING_ROLES = ("head", "neck", "left_shoulder", "right_shoulder", "left_upper_arm",
                  "right_upper_arm", "left_forearm", "right_forearm", "left_hand", "right_hand")


def measurement_camera(scene: Any, obj: Any, bone_map: dict[str, str],
                       margin: float = 1.15) -> Any:
    """An orthographic camera in front of the rig around its head, arm and hand bones (the
    batch's framing when these figures were measured). Kept here, not the preview camera
    (app.blender.framing, which frames the skinned meshes tighter): `project` is the
    orthographic image plane, and in the preview camera's tighter frames MediaPipe found both
    hands in 4 of 6 frames instead of 6 of 6 (tests/test_video.py's 6 frames)."""
    from mathutils import Vector
    names = [bone_map[r] for r in _FRAMING_ROLES if r in bone_map]
    if not names:
        raise ValueError(f"rig {obj.name!r}: no head/arm bones to frame")
    scene.frame_set(scene.frame_current)  # pose bone heads and tails of the pose just applied
    world = obj.matrix_world
    points = np.array([world @ p for n in names if n in obj.pose.bones
                       for p in (obj.pose.bones[n].head, obj.pose.bones[n].tail)],
                      dtype=np.float64).reshape(-1, 3)
    arms = [bone_map.get("left_upper_arm"), bone_map.get("right_upper_arm")]
    if all(arms):
        lateral = (world @ obj.pose.bones[arms[0]].head) - (world @ obj.pose.bones[arms[1]].head)
    else:
        lateral = world.to_3x3() @ Vector((1.0, 0.0, 0.0))
    up = Vector((0.0, 0.0, 1.0))
    lateral = (lateral - up * lateral.dot(up)).normalized()
    forward = lateral.cross(up).normalized()  # the signer faces this way (left x up)
    lat, upv, fwd = (np.array(v) for v in (lateral, up, forward))
    u, v, w = points @ lat, points @ upv, points @ fwd
    center = lat * (u.min() + u.max()) / 2 + upv * (v.min() + v.max()) / 2 + fwd * w.mean()
    width, height = u.max() - u.min(), v.max() - v.min()
    aspect = scene.render.resolution_x / scene.render.resolution_y
    data = bpy.data.cameras.new("Measure Camera")
    data.type = 'ORTHO'
    # ortho scale spans the longer side of the frame (sensor fit AUTO)
    scale = max(width, height * aspect) if aspect >= 1 else max(height, width / aspect)
    data.ortho_scale = float(scale * margin)
    data.clip_end = 100.0
    camera = bpy.data.objects.new("Measure Camera", data)
    scene.collection.objects.link(camera)
    camera.location = Vector(center) + forward * (5.0 + float(w.max() - w.min()))
    camera.rotation_euler = (-forward).to_track_quat('-Z', 'Y').to_euler()
    # No view-layer update here, as in the batch's old framing the figures were measured with:
    # the widening in render_video then projects through a not yet evaluated (identity)
    # matrix_world, i.e. it widens to 2.5x the joints' largest world |x|, |y|. Evaluating the
    # camera first frames tighter and MediaPipe lost hands (both hands 4 of 6 frames).
    scene.camera = camera
    return camera


def project(points: np.ndarray, camera: Any) -> np.ndarray:
    """World points -> (x right, y up) in the orthographic camera's image plane (metres)."""
    inv = np.array(camera.matrix_world.inverted())
    local = points @ inv[:3, :3].T + inv[:3, 3]
    return local[..., :2]


def plane_normalise(xy: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """Neck (mid-shoulders) to the origin per frame, median 2-D shoulder width 1."""
    both = seen[:, L_SHOULDER] & seen[:, R_SHOULDER]
    neck = 0.5 * (xy[:, L_SHOULDER] + xy[:, R_SHOULDER])
    width = np.median(np.linalg.norm(xy[both, L_SHOULDER] - xy[both, R_SHOULDER], axis=-1))
    return (xy - neck[:, None]) / width


def offsets(truth: np.ndarray, got: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(50, 2) median truth - got per joint over the frames where it was seen."""
    out = np.zeros(truth.shape[1:])
    for j in range(truth.shape[1]):
        if seen[:, j].any():
            out[j] = np.median(truth[seen[:, j], j] - got[seen[:, j], j], axis=0)
    return out


def swapped(xy: np.ndarray) -> np.ndarray:
    """Every left joint exchanged with its right partner (a handedness mix-up)."""
    from signgen.core.skeleton import MIRROR_INDEX
    return xy[:, MIRROR_INDEX].copy()


def errors(truth: np.ndarray, got: np.ndarray, seen: np.ndarray, have: np.ndarray
           ) -> dict[str, Any]:
    out: dict[str, Any] = {}
    dist = np.linalg.norm(truth - got, axis=-1)
    for name, joints in GROUPS.items():
        joints = [j for j in joints if have[j]]
        ok = seen[:, joints]
        values = dist[:, joints][ok]
        if values.size:
            out[name] = {"median": round(float(np.median(values)), 4),
                         "p95": round(float(np.percentile(values, 95)), 4),
                         "n": int(values.size)}
    return out


def render_video(posed: Posed, result: Any, frames: int, folder: Path) -> tuple[Path, np.ndarray,
                                                                                  Any]:
    """Pose, render and encode every frame; returns the video, the true 2-D joints, the camera."""
    import cv2

    scene = bpy.context.scene
    setup_render(scene, "workbench", RESOLUTION)
    # frame the camera on a few posed frames (the batch's own framing)
    scene.frame_set(1)
    samples = list(range(0, frames, max(1, frames // 6)))
    points = []
    for t in samples:
        posed.apply(result, t)
        points.append(posed.joints_world()[0])
    # The figures in docs/io.md and tests/test_video.py were measured on a black background
    # (setup_render now gives world-less scenes a dark blue one, for the README strip).
    if scene.world is not None and scene.world.name.startswith("SignGen"):
        scene.world = None
    camera = measurement_camera(scene, posed.obj, posed.mapped)
    # the camera saw only the current pose: widen it to all sampled poses
    xy = project(np.concatenate(points), camera)
    camera.data.ortho_scale = float(max(camera.data.ortho_scale,
                                        1.25 * 2 * np.abs(xy).max()))
    settings = scene.render.image_settings
    if "media_type" in settings.bl_rna.properties:
        settings.media_type = 'IMAGE'
    settings.file_format = 'PNG'
    truth = np.zeros((frames, NUM_JOINTS, 2))
    pngs = []
    for t in range(frames):
        posed.apply(result, t)
        world, have = posed.joints_world()
        truth[t] = project(world, camera)
        scene.render.filepath = str(folder / f"frame_{t:04d}.png")
        bpy.ops.render.render(write_still=True)
        pngs.append(scene.render.filepath)
    video = folder / "render.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), float(result.fps),
                             RESOLUTION)
    for png in pngs:
        image = cv2.imread(png)
        if image is None:
            raise RuntimeError(f"{png}: the render wrote no image")
        writer.write(image)
    writer.release()
    return video, truth, camera


def measure(rig: str = str(DEFAULT_RIG), keypoints: str = str(DEFAULT_KEYPOINTS),
            sequence: int = 0, frames: int = 57, start: int = 0,
            out: Path | None = None) -> dict[str, Any]:
    started = time.perf_counter()
    source = load_keypoints(keypoints)[sequence]
    source = source.slice_frames(start, min(start + frames, source.num_frames))
    frames = source.num_frames
    obj = load_rig_scene(rig)
    posed = Posed(obj)
    result = posed.retarget(source)
    with tempfile.TemporaryDirectory(prefix="signgen_video_route_") as tmp:
        folder = Path(out) if out is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        video, truth, camera = render_video(posed, result, frames, folder)
        rendered = time.perf_counter()
        recovered = read_video(video, normalise=False, pose_out=folder / "render.pose")[0]
        imported = time.perf_counter()
        canonical = load_keypoints(folder / "render.pose")[0]  # what the add-on retargets
    _, have = posed.joints_world()
    truth_n = plane_normalise(truth, np.broadcast_to(have, truth.shape[:2]))
    seen = recovered.mask
    got_n = plane_normalise(recovered.joints[..., :2].astype(np.float64), seen)
    report: dict[str, Any] = {
        "rig": Path(rig).name, "keypoints": f"{Path(keypoints).name}[{sequence}]",
        "frames": frames, "resolution": list(RESOLUTION), "fps": recovered.fps,
        "body_found": round(float((seen[:, L_SHOULDER] & seen[:, R_SHOULDER]).mean()), 4),
        "hand_detected": recovered.meta["hand_detected"],
        "video_vs_rig": errors(truth_n, got_n, seen & have, have),
        # the same with each joint's constant offset removed (median over the frames): what is
        # left is noise; the difference is where MediaPipe puts a joint vs the rig's bone head
        "video_vs_rig_offset_removed": errors(truth_n, got_n + offsets(truth_n, got_n, seen),
                                              seen & have, have),
        # control: the same comparison against the truth with left and right swapped (the
        # likeliest bug of this route) must be far worse, or the metric could not tell
        "control_swapped_sides": errors(swapped(truth_n), got_n, seen & have, have)}
    # the whole route: the recovered skeleton retargeted onto the same rig, posed, projected
    back = posed.retarget(canonical)
    again = np.zeros_like(truth)
    for t in range(frames):
        posed.apply(back, t)
        again[t] = project(posed.joints_world()[0], camera)
    again_n = plane_normalise(again, np.broadcast_to(have, truth.shape[:2]))
    # only frames where the importer saw the part are compared (the rest is the gap policy's)
    report["retargeted_vs_rig"] = errors(truth_n, again_n, seen & have, have)
    report["retargeted_all_frames"] = errors(truth_n, again_n,
                                             np.broadcast_to(have, seen.shape).copy(), have)
    report["seconds"] = {"render": round(rendered - started, 1),
                         "import": round(imported - rendered, 1),
                         "import_fps": round(frames / max(imported - rendered, 1e-9), 2)}
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rig", default=str(DEFAULT_RIG))
    p.add_argument("--keypoints", default=str(DEFAULT_KEYPOINTS))
    p.add_argument("--sequence", type=int, default=0)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--frames", type=int, default=57)
    p.add_argument("--out", default="", help="keep the frames, video and .pose here")
    p.add_argument("--json", default="", help="also write the report here")
    args = p.parse_args(argv)
    report = measure(args.rig, args.keypoints, args.sequence, args.frames, args.start,
                     Path(args.out) if args.out else None)
    text = json.dumps(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
