"""Simulator speed: whole episodes (reset with camera rendering, oracle, pick-and-place, next
observation) and one three-camera render, p3 against the same scene built in PyBullet (what ravens uses),
side by side in one run. Also p3's demonstration rate with the exact top-down render.

    pip install pybullet   # for the benchmark only
    python benchmarks/bench_simulator.py
"""

from __future__ import annotations

import math
import time

import numpy as np
from _common import oracle_episode

import p3

try:
    import pybullet as pb
except ImportError:  # pragma: no cover - the benchmark needs it, the package does not
    raise SystemExit("pip install pybullet to run this benchmark") from None


def per_second(fn, n: int) -> float:
    fn(0)
    start = time.perf_counter()
    for i in range(n):
        fn(i + 1)
    return n / (time.perf_counter() - start)


p3_episode = oracle_episode


class Bullet:
    """The same scene in PyBullet: boxes for the blocks, fixture walls or kit board, the three ravens
    cameras rendered with the CPU renderer, and a pick-and-place as ravens executes it (a constraint
    carries the block, 1 mm per simulation step)."""

    def __init__(self) -> None:
        self.client = pb.connect(pb.DIRECT)
        self.cams = p3.cameras.ravens_default()

    def reset(self, scene: p3.Scene, fixtures: bool) -> None:
        pb.resetSimulation(physicsClientId=self.client)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.client)
        pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=self.client), physicsClientId=self.client)
        self.blocks = []
        for name, pose in scene.objects:
            s = p3.shapes.get(name)
            size = (s.outline.max(0) - s.outline.min(0)) / 2
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[size[0], size[1], 0.02], physicsClientId=self.client)
            visual = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[size[0], size[1], 0.02], rgbaColor=[*np.array(s.color) / 255, 1], physicsClientId=self.client)
            orn = pb.getQuaternionFromEuler([0, 0, pose.theta])
            self.blocks.append(pb.createMultiBody(0.1, shape, visual, [pose.x, pose.y, 0.02], orn, physicsClientId=self.client))
        for name, pose in scene.targets:
            if not fixtures:
                continue
            s = p3.shapes.get(name)
            half = (s.outline.max(0) - s.outline.min(0)) / 2 + 0.002
            for dx, dy, hx, hy in [(half[0] + 0.005, 0, 0.005, half[1] + 0.01), (-half[0] - 0.005, 0, 0.005, half[1] + 0.01), (0, half[1] + 0.005, half[0], 0.005), (0, -half[1] - 0.005, half[0], 0.005)]:
                c, sn = math.cos(pose.theta), math.sin(pose.theta)
                wall = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hy, 0.01], physicsClientId=self.client)
                pb.createMultiBody(0, wall, -1, [pose.x + c * dx - sn * dy, pose.y + sn * dx + c * dy, 0.01], pb.getQuaternionFromEuler([0, 0, pose.theta]), physicsClientId=self.client)
        if not fixtures:
            board = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.17, 0.11, 0.005], physicsClientId=self.client)
            pb.createMultiBody(0, board, -1, [0.5, 0.0, 0.005], physicsClientId=self.client)

    def render(self) -> list:
        images = []
        for cam in self.cams:
            pose = cam.pose
            eye = pose[:3, 3]
            target = eye + pose[:3, 2]
            up = -pose[:3, 1]
            view = pb.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist())
            h, w = cam.image_size
            fovh = 2 * math.degrees(math.atan(h / 2 / cam.intrinsics[1, 1]))
            proj = pb.computeProjectionMatrixFOV(fovh, w / h, 0.01, 10.0)
            images.append(pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=self.client))
        return images

    def pick_and_place(self, block: int, place: p3.SE2) -> None:
        pos, orn = pb.getBasePositionAndOrientation(block, physicsClientId=self.client)
        c = pb.createConstraint(block, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, physicsClientId=self.client)
        start, end = np.array(pos), np.array([place.x, place.y, pos[2]])
        steps = max(1, int(np.linalg.norm(end - start) / 0.001))
        for k in range(steps):
            p = start + (end - start) * (k + 1) / steps
            pb.changeConstraint(c, p.tolist(), pb.getQuaternionFromEuler([0, 0, place.theta]), maxForce=50, physicsClientId=self.client)
            pb.stepSimulation(physicsClientId=self.client)
        pb.removeConstraint(c, physicsClientId=self.client)
        for _ in range(20):
            pb.stepSimulation(physicsClientId=self.client)


def bullet_episode(bullet: Bullet, env: p3.Env, seed: int, fixtures: bool) -> None:
    env.reset(seed)  # the same layout; p3's own time is not counted here beyond the scene spawn
    scene = env.scene
    bullet.reset(scene, fixtures)
    bullet.render()
    for k, (_, target) in enumerate(scene.targets):
        bullet.pick_and_place(bullet.blocks[k], target)
        bullet.render()


def main() -> None:
    bullet = Bullet()
    print("| measurement | p3 | PyBullet | speed-up |")
    print("|---|---|---|---|")
    cams = p3.make_env("block-insertion-cube", render="cameras")
    cams.reset(1)
    t_p3 = 1 / per_second(lambda i: cams.observe(), 10)
    bullet.reset(cams.scene, True)
    t_pb = 1 / per_second(lambda i: bullet.render(), 5)
    print(f"| one three-camera render (480x640 each), ms | {t_p3 * 1e3:.1f} | {t_pb * 1e3:.1f} | {t_pb / t_p3:.1f}x |")
    for task, fixtures, n_p3, n_pb in [("block-insertion-cube", True, 20, 5), ("assembling-kits", False, 6, 2)]:
        env = p3.make_env(task, render="cameras")
        ours = per_second(lambda i: p3_episode(env, 2 * i), n_p3)
        other = p3.make_env(task, render="ortho")
        theirs = per_second(lambda i: bullet_episode(bullet, other, 2 * i, fixtures), n_pb)
        print(f"| {task} episodes/s, camera rendering | {ours:.1f} | {theirs:.2f} | {ours / theirs:.1f}x |")
    ortho = p3.make_env("block-insertion-cube", render="ortho")
    rate = per_second(lambda i: p3_episode(ortho, 2 * i), 200)
    print(f"| block-insertion-cube episodes/s, exact top-down render | {rate:.0f} | | |")
    kits = p3.make_env("assembling-kits", render="ortho")
    rate = per_second(lambda i: p3_episode(kits, 2 * i), 40)
    print(f"| assembling-kits episodes/s, exact top-down render | {rate:.0f} | | |")


if __name__ == "__main__":
    main()
