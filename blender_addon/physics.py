"""The ``physics`` batch job: drop objects onto a floor with Blender's rigid-body
simulation (Bullet) and report where they settle.

    python blender_addon/batch.py physics REQUEST.json RESULT.json

Plain data in, plain data out (the planner, :mod:`pipeline.planning.physics`, makes the
request and checks the result; nothing random happens here)::

    REQUEST {"settings": {"fps", "substeps", "solver_iterations", "frames", "max_frames",
                          "friction", "restitution", "linear_damping", "angular_damping",
                          "margin_m"},     # the recipe's placement.physics, all of them
             "scenes": [{"key": str, "floor_half_m": h,
                         "objects": [{"id": int, "T_start": 4x4 (y-up world),
                                      "parts": [[[x, y, z], ...], ...],   # convex pieces, object frame m
                                      "mass_kg": m}]}]}
    RESULT  {"scenes": [{"key", "T": {"<id>": 4x4 (y-up world)}, "speed_m_s": {"<id>": v},
                         "seconds": s}], "blender_version": str}

Collision shapes: one convex piece → ``CONVEX_HULL``; several (a convex decomposition
of a concave model) → a ``COMPOUND`` parent with one ``CONVEX_HULL`` child per piece.
The floor is a thick passive box whose top is y = 0. Every conversion between the
y-up world and Blender's z-up one is :mod:`pipeline.core.frames`'.
"""
import argparse
import json
import os
import time

import bpy
import numpy as np
from mathutils import Matrix

from pipeline.core import frames

from .scene_utils import blender_matrix

#: The request's settings: the recipe's ``placement.physics`` (its values live there only:
#: :class:`pipeline.planning.recipe_schema.PhysicsSettings`); a missing one is an error.
REQUIRED_SETTINGS = ("fps", "substeps", "solver_iterations", "frames", "max_frames", "friction",
                     "restitution", "linear_damping", "angular_damping", "margin_m")
#: How the simulation decides a body is still, fixed here (not recipe values: the planner's
#: own check of the result, ``placement.rest_speed_m_s``, is what accepts a scene):
#: stop once every body moved slower than ``still_speed_m_s`` for 1/4 s; Bullet's sleeping
#: thresholds.
STILLNESS = {"still_speed_m_s": 0.005, "sleep_linear_m_s": 0.02, "sleep_angular_rad_s": 0.3}


def simulation_settings(request: dict) -> dict:
    """The request's settings plus :data:`STILLNESS`; ``ValueError`` naming any missing key."""
    given = request.get("settings") or {}
    missing = [k for k in REQUIRED_SETTINGS if k not in given]
    if missing:
        raise ValueError(f"physics request: settings lack {', '.join(missing)} (the recipe's placement.physics)")
    return {**given, **STILLNESS}


def _mesh_object(name, verts_gltf, collection):
    """A convex-hull mesh object of points given in glTF (y-up) axes."""
    import bmesh

    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    for v in frames.gltf_to_blender_points(np.asarray(verts_gltf, dtype=np.float64)):
        bm.verts.new([float(c) for c in v])
    bmesh.ops.convex_hull(bm, input=bm.verts[:])
    bm.to_mesh(me)
    bm.free()
    obj = bpy.data.objects.new(name, me)
    collection.objects.link(obj)
    return obj


def _add_body(obj, kind, shape, s, mass=1.0):
    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj]):
        bpy.ops.rigidbody.object_add(type=kind)
    rb = obj.rigid_body
    rb.collision_shape = shape
    rb.friction = float(s["friction"])
    rb.restitution = float(s["restitution"])
    rb.use_margin = True
    rb.collision_margin = float(s["margin_m"])
    if kind == "ACTIVE":
        rb.mass = float(mass)
        rb.linear_damping = float(s["linear_damping"])
        rb.angular_damping = float(s["angular_damping"])
        # Bullet's sleeping: a body this slow stops (no rolling friction in Blender, so
        # cylinders and spheres on their side would otherwise roll on for seconds)
        rb.use_deactivation = True
        rb.deactivate_linear_velocity = float(s["sleep_linear_m_s"])
        rb.deactivate_angular_velocity = float(s["sleep_angular_rad_s"])
    return rb


def settle_scene(scene_req: dict, s: dict) -> dict:
    """Simulate one scene from an empty file; returns its RESULT entry."""
    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    coll = sc.collection
    with bpy.context.temp_override(scene=sc):
        bpy.ops.rigidbody.world_add()
    world = sc.rigidbody_world
    world.substeps_per_frame = int(s["substeps"])
    world.solver_iterations = int(s["solver_iterations"])
    sc.render.fps = int(s["fps"])
    n_max = max(int(s["frames"]), int(s["max_frames"]))
    sc.frame_start, sc.frame_end = 1, n_max + 1
    world.point_cache.frame_start, world.point_cache.frame_end = 1, n_max + 1

    h = float(scene_req["floor_half_m"])
    floor = _mesh_object("pf_floor", [[x * h, y * h, z * h] for x in (-1, 1) for y in (-1, 0) for z in (-1, 1)], coll)
    # not BOX: Bullet centres a box shape on the object origin, here the floor's top face
    _add_body(floor, "PASSIVE", "CONVEX_HULL", s)

    bodies = {}
    for o in scene_req["objects"]:
        parts = o["parts"]
        M = blender_matrix(frames.gltf_to_blender_transform(o["T_start"]))
        if len(parts) == 1:
            obj = _mesh_object(f"pf_{o['id']}", parts[0], coll)
            obj.matrix_world = M
            _add_body(obj, "ACTIVE", "CONVEX_HULL", s, o.get("mass_kg", 1.0))
        else:
            # compound parent: rigid bodies need mesh objects, so an empty mesh
            obj = bpy.data.objects.new(f"pf_{o['id']}", bpy.data.meshes.new(f"pf_{o['id']}"))
            coll.objects.link(obj)
            obj.matrix_world = M
            for k, part in enumerate(parts):
                child = _mesh_object(f"pf_{o['id']}_{k}", part, coll)
                child.parent = obj
                child.matrix_parent_inverse = Matrix.Identity(4)
                _add_body(child, "ACTIVE", "CONVEX_HULL", s)
            _add_body(obj, "ACTIVE", "COMPOUND", s, o.get("mass_kg", 1.0))
        bodies[int(o["id"])] = obj

    # at least `frames` frames, then on until everything has been still for 1/4 s (or `max_frames`)
    last, speed, still = {}, {}, 0
    dt = 1.0 / float(s["fps"])
    f = 0
    for f in range(1, n_max + 2):
        sc.frame_set(f)
        now = {i: np.array(b.matrix_world, dtype=np.float64) for i, b in bodies.items()}
        if last:
            # speed of the fastest vertex-ish point: centre motion plus rotation times a 0.1 m arm
            speed = {str(i): float(np.linalg.norm(now[i][:3, 3] - last[i][:3, 3])
                                   + 0.1 * np.linalg.norm(now[i][:3, :3] - last[i][:3, :3])) / dt for i in now}
        last = now
        still = still + 1 if speed and max(speed.values()) < float(s["still_speed_m_s"]) else 0
        if f > int(s["frames"]) and still >= max(1, int(s["fps"]) // 4):
            break
    return {"key": scene_req["key"], "T": {str(i): frames.blender_to_gltf_transform(M).tolist() for i, M in last.items()},
            "speed_m_s": speed, "frames": f, "seconds": round(time.perf_counter() - t0, 4)}


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="batch.py physics", description="settle objects with rigid-body physics")
    parser.add_argument("request")
    parser.add_argument("result")
    args = parser.parse_args(argv)
    with open(args.request, encoding="utf-8") as f:
        req = json.load(f)
    s = simulation_settings(req)
    out = {"scenes": [settle_scene(r, s) for r in req["scenes"]], "blender_version": bpy.app.version_string}
    tmp = args.result + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(out, f)
    os.replace(tmp, args.result)  # atomic: the planner never reads half a result
    return 0
