import math

import numpy as np
import pytest

import p3
from p3 import SE2


def solve(env, seed):
    env.reset(seed)
    results = []
    for k in range(env.max_steps):
        oracle = p3.Oracle(env.scene, seed=seed * 100 + k)
        i, pick = oracle.sample_pick()
        r = env.step(pick, oracle.sample_place(i, pick))
        results.append(r)
        if r.done:
            break
    return results


def test_tasks_are_registered_and_unknown_names_list_them():
    names = p3.sim.task_names()
    assert names[:7] == [f"block-insertion-{s}" for s in p3.shapes.INSERTION]
    assert names[7:] == ["assembling-kits", "assembling-kits-unseen"]
    with pytest.raises(p3.UnknownNameError, match="known: block-insertion-l"):
        p3.make_env("block-insertion-sphere")


def test_bad_environment_arguments():
    with pytest.raises(p3.InvalidParameterError, match="render"):
        p3.make_env("block-insertion-cube", render="pinhole")
    with pytest.raises(p3.InvalidParameterError, match="depth_noise"):
        p3.make_env("block-insertion-cube", depth_noise=-1.0)
    env = p3.make_env("block-insertion-cube", render="ortho")
    with pytest.raises(p3.InvalidParameterError, match="reset"):
        env.scene
    env.reset(0)
    with pytest.raises(p3.InvalidParameterError, match="object_index"):
        env.is_placed(3)


def test_camera_observation_has_fused_maps_and_raw_images():
    env = p3.make_env("block-insertion-t", render="cameras")
    obs = env.reset(1)
    assert obs.height.shape == (320, 160) and obs.height.dtype == np.float32
    assert obs.color.shape == (320, 160, 3) and obs.color.dtype == np.uint8
    assert len(obs.camera_images) == 3
    for color, depth in obs.camera_images:
        assert color.shape == (480, 640, 3) and color.dtype == np.uint8
        assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert p3.make_env("block-insertion-t", render="ortho").reset(1).camera_images == []


@pytest.mark.parametrize("task", ["block-insertion-l", "assembling-kits", "assembling-kits-unseen"])
def test_cameras_agree_with_the_exact_render_where_both_see_the_surface(task):
    cam = p3.make_env(task, render="cameras").reset(3)
    ortho = p3.make_env(task, render="ortho").reset(3)
    h = ortho.height
    # Away from height edges (where a camera sees a side wall), and where the cameras saw something.
    flat = np.ones_like(h, bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            flat &= np.roll(np.roll(h, dr, 0), dc, 1) == h
    seen = cam.color.any(axis=-1)
    both = flat & seen
    assert both.mean() > 0.8
    np.testing.assert_allclose(cam.height[both], h[both], atol=2e-4)
    assert np.mean(np.all(cam.color[both] == ortho.color[both], axis=-1)) > 0.99


def test_depth_noise_is_seeded():
    a = p3.make_env("block-insertion-cube", depth_noise=0.002).reset(5)
    b = p3.make_env("block-insertion-cube", depth_noise=0.002).reset(5)
    clean = p3.make_env("block-insertion-cube").reset(5)
    np.testing.assert_array_equal(a.camera_images[0][1], b.camera_images[0][1])
    assert not np.array_equal(a.camera_images[0][1], clean.camera_images[0][1])


@pytest.mark.parametrize("task", p3.sim.task_names())
def test_the_oracle_solves_each_task_step_by_step(task):
    env = p3.make_env(task, render="ortho")
    for seed in (1, 3):
        results = solve(env, seed)
        assert results[-1].done and all(r.success and r.grasped and r.failure is None for r in results)
        assert all(env.is_placed(i) for i in range(len(env.scene.objects)))
        t_mm, r_deg = results[-1].execution_error
        assert t_mm < 1.0 and r_deg < 1.0


def test_step_result_describes_the_outcome():
    env = p3.make_env("block-insertion-cube", render="ortho")
    env.reset(7)
    scene = env.scene
    obj = scene.objects[0][1]
    target = scene.targets[0][1]
    # Nothing under the gripper: a corner of the workspace, far from the cube and the fixture.
    corner = max([SE2(0.27, -0.48, 0), SE2(0.73, 0.48, 0)], key=lambda c: math.hypot(c.x - obj.x, c.y - obj.y))
    r = env.step(corner, target)
    assert r.failure == "nothing_grasped" and not r.grasped and not r.success and r.object_index is None
    # Outside the workspace.
    assert env.step(SE2(1.5, 0.0, 0.0), target).failure == "out_of_workspace"
    # Released 3 cm off the slot, across the fixture wall: it rests on top, not flat.
    pick = scene.grasp_segments()[0].pose_at(0.5)
    r = env.step(pick, target @ SE2(0.0, 0.03, 0.0))
    assert r.grasped and r.failure == "not_flat" and not r.success and r.done


def test_grasping_a_block_inside_its_fixture_lands_on_the_walls():
    env = p3.make_env("block-insertion-cube", render="ortho")
    solve(env, 9)
    # The cube sits in its slot, 2 mm from 10 mm thick walls: open jaws land on the walls.
    cube = env.scene.objects[0][1]
    r = env.step(cube, SE2(0.5, 0.0, 0.0))
    assert r.failure == "collision_on_descent"


def test_the_same_seed_and_actions_give_the_same_results():
    def run():
        env = p3.make_env("assembling-kits", render="ortho")
        rs = solve(env, 11)
        return [(r.object_pose.as_array().tolist(), r.execution_error) for r in rs], env.observe().height

    (a, ha), (b, hb) = run(), run()
    assert a == b
    np.testing.assert_array_equal(ha, hb)


def test_simulate_grasp_rejects_bad_input():
    with pytest.raises(p3.UnknownNameError):
        p3.sim.simulate_grasp("blob", SE2(), SE2())
    with pytest.raises(p3.InvalidParameterError, match="grip_force"):
        p3.sim.simulate_grasp("cube", SE2(), SE2(), grip_force=-1.0)


def test_split_seeds_are_disjoint():
    train = {p3.sim.split_seed("train", i) for i in range(100)}
    test = {p3.sim.split_seed("test", i) for i in range(100)}
    assert not train & test and all(s % 2 == 0 for s in train)
    with pytest.raises(p3.InvalidParameterError):
        p3.sim.split_seed("val", 0)
