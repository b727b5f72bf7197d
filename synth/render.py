"""Labelled depth rendering of posed bodies and static meshes with pyrender.

One :class:`DepthRenderer` owns one offscreen OpenGL context (EGL when
``PYOPENGL_PLATFORM=egl``) and one scene, reused for every image. A single
pass with pyrender's segmentation flag gives both the depth buffer and a
colour buffer whose channels encode, per pixel, the body-part id (red) and
the person index (green). Every person is uploaded as one mesh node per body
part (its faces grouped by ``face_parts``); static scene meshes (floor, walls,
furniture) are mapped to black, so they occlude and show in depth with label 0.

Speed: uploading a body's vertex buffers costs about as much as rasterising
it on Mesa's software renderer, so a person slot keeps its GL buffers while
consecutive bodies share the same triangles (the same ``BodyModel`` in a new
pose) and only rewrites the vertex positions in place; static meshes stay
uploaded for as long as the same object is passed again.
"""

from __future__ import annotations

import os
import weakref

# Headless machines render through EGL; an explicit user choice wins. Must be
# set before PyOpenGL is first imported.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
# Mesa's software rasterizer (llvmpipe) starts one thread per core by
# default; for these small scenes the hand-off costs more than it gains
# (benchmarks/bench_synth.py: ~21 vs ~16 images/s on 2 cores), and parallel
# workers already use every core. Read when the first GL context is made.
os.environ.setdefault("LP_NUM_THREADS", "1")

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from depthskel.camera import Intrinsics, invert_rigid, opengl_from_opencv, transform_points
from depthskel.errors import check_shape
from depthskel.parts import BACKGROUND, N_PARTS

DEFAULT_ZNEAR = 0.05
"""metres: near clipping plane; closer surfaces are not rendered."""

DEFAULT_ZFAR = 30.0
"""metres: far clipping plane; farther surfaces are not rendered."""

PIXEL_CENTRE_OFFSET = 0.5
"""pixels: OpenCV puts pixel centres at integer coordinates, OpenGL's window
coordinates put them at half-integers, so pyrender's principal point is the
OpenCV one plus this (checked by the projection test)."""

PART_CHANNEL = 0
"""Colour channel of the segmentation image that carries the part id."""

PERSON_CHANNEL = 1
"""Colour channel of the segmentation image that carries the person index."""

MAX_PERSONS = 254
"""Most people one image can hold (person index fits one uint8 channel)."""

ROI_MARGIN_PX = 2
"""pixels: margin around the people's projected bounding box that is rendered."""

STATIC_COLOUR = (0, 0, 0)
"""Segmentation colour of static meshes: label 0, person 0 (not a person)."""


def _keep_display_alive(platform) -> None:
    """Make a pyrender EGL platform destroy only its own context on delete.

    pyrender's EGL ``delete_context`` also calls ``eglTerminate`` on the
    display, which every EGL context of the process shares: deleting (or
    garbage-collecting) one renderer would break all others alive in the
    process (a thread-local renderer of a finished worker thread, say).
    """
    if not hasattr(platform, "_egl_display"):
        return

    def delete_context() -> None:
        from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent

        display, context = platform._egl_display, platform._egl_context
        if display is not None and context is not None:
            eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
            eglDestroyContext(display, context)
        platform._egl_context = None
        platform._egl_display = None

    platform.delete_context = delete_context


def _is_person(obj) -> bool:
    return hasattr(obj, "face_parts") and hasattr(obj, "vertices") and hasattr(obj, "faces")


@dataclass
class _PartGroups:
    """Faces of one mesh grouped by part, with per-part vertex index maps.

    ``parts[i]`` is the part id of group i, ``vertex_index[i]`` the (m_i,)
    int64 indices into the full vertex array and ``local_faces[i]`` the
    (f_i, 3) int32 faces re-indexed into that group's vertices.
    """

    faces: np.ndarray
    face_parts: np.ndarray
    parts: list[int] = field(default_factory=list)
    vertex_index: list[np.ndarray] = field(default_factory=list)
    local_faces: list[np.ndarray] = field(default_factory=list)

    def matches(self, faces: np.ndarray, face_parts: np.ndarray) -> bool:
        if faces is self.faces and face_parts is self.face_parts:
            return True
        return (
            faces.shape == self.faces.shape
            and face_parts.shape == self.face_parts.shape
            and np.array_equal(faces, self.faces)
            and np.array_equal(face_parts, self.face_parts)
        )


def part_groups(faces: np.ndarray, face_parts: np.ndarray) -> _PartGroups:
    """Group a labelled mesh's faces by part.

    Parameters
    ----------
    faces : (F, 3) int
        Vertex indices of each triangle.
    face_parts : (F,) uint8
        Part id 1..24 of each triangle.

    Returns
    -------
    _PartGroups
        One group per part present, in increasing part id.
    """
    faces = np.asarray(faces)
    face_parts = np.asarray(face_parts)
    check_shape("faces", faces, (None, 3))
    check_shape("face_parts", face_parts, (faces.shape[0],))
    if face_parts.size and (face_parts.min() < 1 or face_parts.max() > N_PARTS):
        raise ValueError(f"face_parts: expected part ids in 1..{N_PARTS}, got {face_parts.min()}..{face_parts.max()}")
    groups = _PartGroups(faces=faces, face_parts=face_parts)
    order = np.argsort(face_parts, kind="stable")
    sorted_parts = face_parts[order]
    starts = np.flatnonzero(np.r_[True, sorted_parts[1:] != sorted_parts[:-1]])
    ends = np.r_[starts[1:], len(order)]
    for s, e in zip(starts, ends, strict=True):
        f = faces[order[s:e]]
        vidx, inverse = np.unique(f, return_inverse=True)
        groups.parts.append(int(sorted_parts[s]))
        groups.vertex_index.append(vidx.astype(np.int64))
        groups.local_faces.append(inverse.reshape(-1, 3).astype(np.int32))
    return groups


class _PersonSlot:
    """GL-side copy of one person: one pyrender node per body part."""

    def __init__(self, groups: _PartGroups, nodes: list, primitives: list):
        self.groups = groups
        self.nodes = nodes
        self.primitives = primitives
        self.source = None  # the PosedBody last uploaded


class DepthRenderer:
    """Renders depth and part-label images of people and static meshes.

    Parameters
    ----------
    intrinsics : depthskel.camera.Intrinsics
        Image size and pinhole parameters (OpenCV convention).
    znear, zfar : float, metres
        Clipping planes; surfaces outside [znear, zfar] are not rendered.

    Notes
    -----
    Not thread-safe: the GL context is made current on the calling thread
    for each render. Make one renderer per thread or process.
    """

    def __init__(self, intrinsics: Intrinsics, znear: float = DEFAULT_ZNEAR, zfar: float = DEFAULT_ZFAR):
        import pyrender

        if not 0 < znear < zfar:
            raise ValueError(f"znear, zfar: expected 0 < znear < zfar, got {znear}, {zfar}")
        self.intrinsics = intrinsics
        self.znear = float(znear)
        self.zfar = float(zfar)
        self._pyrender = pyrender
        self._scene = pyrender.Scene(bg_color=(0.0, 0.0, 0.0, 0.0), ambient_light=(0.0, 0.0, 0.0))
        camera = pyrender.IntrinsicsCamera(
            fx=intrinsics.fx,
            fy=intrinsics.fy,
            cx=intrinsics.cx + PIXEL_CENTRE_OFFSET,
            cy=intrinsics.cy + PIXEL_CENTRE_OFFSET,
            znear=self.znear,
            zfar=self.zfar,
        )
        self._camera_node = self._scene.add(camera, pose=np.eye(4))
        self._gl = pyrender.OffscreenRenderer(intrinsics.width, intrinsics.height)
        _keep_display_alive(self._gl._platform)
        # Read back only the region the people cover (see _read_framebuffer);
        # an instance attribute, so other pyrender renderers are untouched. A
        # weak reference, so the renderer does not keep itself alive.
        self._read_box = (0, 0, intrinsics.width, intrinsics.height)
        me = weakref.ref(self)
        self._gl._renderer._read_main_framebuffer = lambda scene, flags: me()._read_framebuffer(scene, flags)
        self._people: list[_PersonSlot] = []
        self._static: dict[int, tuple[object, object]] = {}
        self._groups_cache: list[_PartGroups] = []
        self.n_uploads = 0
        """Number of person meshes uploaded as new GL buffers (for tests)."""

    # -- lifetime -----------------------------------------------------------
    def close(self) -> None:
        """Release this renderer's GL objects and context."""
        gl, self._gl = self._gl, None
        if gl is not None:
            gl.delete()

    def __enter__(self) -> DepthRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- scene management ---------------------------------------------------
    def _groups_for(self, person) -> _PartGroups:
        faces, face_parts = person.faces, person.face_parts
        for g in self._groups_cache:
            if g.matches(faces, face_parts):
                return g
        g = part_groups(faces, face_parts)
        # A handful of body models in flight at once (several people per
        # scene); keep the most recent ones.
        self._groups_cache = ([g] + self._groups_cache)[: 2 * max(len(self._people), 4)]
        return g

    def _new_person_slot(self, groups: _PartGroups, vertices: np.ndarray) -> _PersonSlot:
        pyrender = self._pyrender
        nodes, prims = [], []
        for vidx, local in zip(groups.vertex_index, groups.local_faces, strict=True):
            prim = pyrender.Primitive(positions=vertices[vidx].astype(np.float32), indices=local)
            nodes.append(self._scene.add(pyrender.Mesh([prim])))
            prims.append(prim)
        self.n_uploads += 1
        return _PersonSlot(groups, nodes, prims)

    def _remove_person_slot(self, slot: _PersonSlot) -> None:
        for node in slot.nodes:
            self._scene.remove_node(node)

    def _update_person_slot(self, slot: _PersonSlot, vertices: np.ndarray) -> None:
        """Rewrite the vertex positions of an uploaded person in place."""
        from OpenGL.GL import GL_ARRAY_BUFFER, glBindBuffer, glBufferSubData

        made_current = False
        for node, prim, vidx in zip(slot.nodes, slot.primitives, slot.groups.vertex_index, strict=True):
            positions = np.ascontiguousarray(vertices[vidx], dtype=np.float32)
            prim.positions = positions
            node.mesh._bounds = None
            # The primitive was created with positions only, so its first
            # buffer holds exactly the (m, 3) float32 positions.
            if prim._in_context() and prim._buffers:
                if not made_current:
                    self._gl._platform.make_current()
                    made_current = True
                glBindBuffer(GL_ARRAY_BUFFER, prim._buffers[0])
                glBufferSubData(GL_ARRAY_BUFFER, 0, positions.nbytes, positions)
        if made_current:
            glBindBuffer(GL_ARRAY_BUFFER, 0)

    def _sync_people(self, people: Sequence) -> dict:
        seg = {}
        for k, person in enumerate(people):
            vertices = np.asarray(person.vertices)
            check_shape(f"objects[person {k + 1}].vertices", vertices, (None, 3))
            groups = self._groups_for(person)
            slot = self._people[k] if k < len(self._people) else None
            if slot is not None and slot.groups is groups:
                if slot.source is not person:
                    self._update_person_slot(slot, vertices)
            else:
                if slot is not None:
                    self._remove_person_slot(slot)
                slot = self._new_person_slot(groups, vertices)
                if k < len(self._people):
                    self._people[k] = slot
                else:
                    self._people.append(slot)
            slot.source = person
            for node, part in zip(slot.nodes, groups.parts, strict=True):
                colour = [0, 0, 0]
                colour[PART_CHANNEL] = part
                colour[PERSON_CHANNEL] = k + 1
                seg[node] = colour
        for slot in self._people[len(people):]:
            self._remove_person_slot(slot)
        del self._people[len(people):]
        return seg

    def _sync_static(self, meshes: Sequence) -> dict:
        pyrender = self._pyrender
        seg = {}
        wanted = {id(m): m for m in meshes}
        for key in list(self._static):
            if key not in wanted:
                _, node = self._static.pop(key)
                self._scene.remove_node(node)
        for key, mesh in wanted.items():
            if key not in self._static:
                prim = pyrender.Primitive(
                    positions=np.asarray(mesh.vertices, dtype=np.float32),
                    indices=np.asarray(mesh.faces, dtype=np.int32),
                )
                self._static[key] = (mesh, self._scene.add(pyrender.Mesh([prim])))
            # pyrender skips nodes missing from seg_node_map entirely (not
            # even in depth), so static meshes are mapped to black explicitly.
            seg[self._static[key][1]] = list(STATIC_COLOUR)
        return seg

    # -- fast framebuffer path ----------------------------------------------
    def _region_of_interest(self, people: Sequence, world_from_camera: np.ndarray):
        """(row0, row1, col0, col1) image box holding every person, or None.

        Pixels outside the projected bounding box of the people's vertices
        are empty when the scene has no static meshes, so only this box is
        cleared, rasterised, resolved and read back.
        """
        intr = self.intrinsics
        if not people:
            return (0, 0, 0, 0)
        cam_from_world = invert_rigid(world_from_camera)
        lo = np.array([np.inf, np.inf])
        hi = -lo
        for person in people:
            pts = transform_points(cam_from_world, person.vertices)
            z = pts[:, 2]
            if z.min() <= self.znear:
                return None  # something crosses the near plane: no simple box
            uv = pts[:, :2] / z[:, None]
            lo = np.minimum(lo, uv.min(axis=0))
            hi = np.maximum(hi, uv.max(axis=0))
        c0 = int(np.floor(lo[0] * intr.fx + intr.cx)) - ROI_MARGIN_PX
        c1 = int(np.ceil(hi[0] * intr.fx + intr.cx)) + ROI_MARGIN_PX + 1
        r0 = int(np.floor(lo[1] * intr.fy + intr.cy)) - ROI_MARGIN_PX
        r1 = int(np.ceil(hi[1] * intr.fy + intr.cy)) + ROI_MARGIN_PX + 1
        r0, r1 = max(r0, 0), min(r1, intr.height)
        c0, c1 = max(c0, 0), min(c1, intr.width)
        if r1 <= r0 or c1 <= c0:
            return (0, 0, 0, 0)
        return (r0, r1, c0, c1)

    def _render_region(self, seg: dict, roi: tuple[int, int, int, int]):
        """One SEG pass limited (scissor) to ``roi``; (depth, labels, persons) full size."""
        from OpenGL.GL import GL_SCISSOR_TEST, glDisable, glEnable, glScissor

        intr = self.intrinsics
        h, w = intr.height, intr.width
        r0, r1, c0, c1 = roi
        depth = np.zeros((h, w), dtype=np.float32)
        labels = np.zeros((h, w), dtype=np.uint8)
        persons = np.zeros((h, w), dtype=np.uint8)
        if r1 <= r0 or c1 <= c0:
            return depth, labels, persons
        # GL window coordinates start at the bottom-left corner.
        box = (c0, h - r1, c1 - c0, r1 - r0)
        self._gl._platform.make_current()
        glEnable(GL_SCISSOR_TEST)
        glScissor(*box)
        self._read_box = box
        try:
            raw_depth, raw_colour = self._gl.render(self._scene, self._pyrender.RenderFlags.SEG, seg)
        finally:
            self._gl._platform.make_current()
            glDisable(GL_SCISSOR_TEST)
        bh, bw = box[3], box[2]
        d = np.frombuffer(raw_depth, dtype=np.float32).reshape(bh, bw)[::-1]
        c = np.frombuffer(raw_colour, dtype=np.uint8).reshape(bh, bw, 4)[::-1]
        hit = d < 1.0
        # Window depth in [0, 1] to OpenGL eye distance (= OpenCV z).
        n, f = self.znear, self.zfar
        with np.errstate(divide="ignore"):
            z = (2.0 * n * f) / (f + n - (2.0 * d - 1.0) * (f - n))
        depth[r0:r1, c0:c1] = np.where(hit, z, 0.0)
        labels[r0:r1, c0:c1] = np.where(hit, c[:, :, PART_CHANNEL], 0)
        persons[r0:r1, c0:c1] = np.where(hit, c[:, :, PERSON_CHANNEL], 0)
        return depth, labels, persons

    def _read_framebuffer(self, scene, flags):
        """Replacement of pyrender's framebuffer read for this renderer only.

        Resolves and reads just the scissor box, colour and depth in one
        blit (NEAREST: the segmentation pass draws every sample alike), and
        returns the raw buffers; :meth:`_render_region` converts them.
        """
        from OpenGL.GL import (
            GL_COLOR_BUFFER_BIT,
            GL_DEPTH_BUFFER_BIT,
            GL_DEPTH_COMPONENT,
            GL_DRAW_FRAMEBUFFER,
            GL_FLOAT,
            GL_NEAREST,
            GL_READ_FRAMEBUFFER,
            GL_RGBA,
            GL_UNSIGNED_BYTE,
            glBindFramebuffer,
            glBlitFramebuffer,
            glReadPixels,
        )

        r = self._gl._renderer
        x, y, bw, bh = self._read_box
        glBindFramebuffer(GL_READ_FRAMEBUFFER, r._main_fb_ms)
        glBindFramebuffer(GL_DRAW_FRAMEBUFFER, r._main_fb)
        glBlitFramebuffer(
            x, y, x + bw, y + bh, x, y, x + bw, y + bh, GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT, GL_NEAREST
        )
        glBindFramebuffer(GL_READ_FRAMEBUFFER, r._main_fb)
        raw_depth = glReadPixels(x, y, bw, bh, GL_DEPTH_COMPONENT, GL_FLOAT)
        raw_colour = glReadPixels(x, y, bw, bh, GL_RGBA, GL_UNSIGNED_BYTE)
        return raw_depth, raw_colour

    # -- rendering ----------------------------------------------------------
    def render(self, objects, world_from_camera: np.ndarray, return_persons: bool = False):
        """Render one depth image with part labels.

        Parameters
        ----------
        objects : PosedBody, trimesh.Trimesh, or a sequence of them
            People (anything with ``vertices``, ``faces`` and ``face_parts``)
            get their part labels and person index k = 1, 2, ... in list
            order; other meshes (``vertices``, ``faces``) are static scene
            geometry with label 0. Passing the same objects again reuses
            their GL buffers.
        world_from_camera : (4, 4) float, OpenCV camera pose in the world frame
        return_persons : bool
            Also return the per-pixel person index.

        Returns
        -------
        depth : (h, w) float32, metres
            OpenCV z of the nearest surface, 0 where nothing was hit.
        labels : (h, w) uint8
            Part id 1..24 where a person is nearest, 0 elsewhere.
        persons : (h, w) uint8, only if ``return_persons``
            Person index 1..K where a person is nearest, 0 elsewhere.
        """
        if self._gl is None:
            raise RuntimeError("DepthRenderer: render() after close()")
        check_shape("world_from_camera", world_from_camera, (4, 4))
        if _is_person(objects) or hasattr(objects, "faces"):
            objects = [objects]
        people = [o for o in objects if _is_person(o)]
        static = [o for o in objects if not _is_person(o)]
        if len(people) > MAX_PERSONS:
            raise ValueError(f"objects: at most {MAX_PERSONS} people per image, got {len(people)}")
        seg = self._sync_people(people)
        seg.update(self._sync_static(static))
        self._scene.set_pose(self._camera_node, opengl_from_opencv(world_from_camera))
        roi = self._region_of_interest(people, world_from_camera) if not static else None
        if roi is None:
            roi = (0, self.intrinsics.height, 0, self.intrinsics.width)
        depth, labels, persons = self._render_region(seg, roi)
        # A pixel whose nearest surface is static keeps label 0 (black);
        # guard against a non-person colour leaking in.
        labels[persons == 0] = BACKGROUND
        if return_persons:
            return depth, labels, persons
        return depth, labels
