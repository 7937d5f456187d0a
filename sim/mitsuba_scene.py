"""The one module that turns a scene model into a Mitsuba scene, and renders frames of it.

Per frame only parameters change (camera poses, LED poses, platform vertices), through
`mi.traverse` + `params.update()`, so the render kernel compiles once. The box pixel
filter and an explicit seed make a frame bitwise reproducible at any thread count.

A probe with a laser renders two scenes of the same geometry and sums their radiance
(light transport is linear): the LEDs and the surroundings, and the laser alone. Light
sampling then spends every sample of the second on the thin stripe instead of picking
the laser now and then among the LEDs, which left the stripe noisy; a scene without a
laser renders exactly as before.
"""

from __future__ import annotations

import math

import numpy as np

from .camera_models import DualFisheye, pixel_rays, project_inside
from .denoise import denoise_radiance
from .geometry import TriMesh
from .laser import laser_geometry, ray_directions, sheet_sigma
from .laser_emitter import emitter_dict, set_laser_pose
from .lighting import led_poses
from .scene import SceneModel, platform_mesh
from .sensors import register, set_pose
from .spec import NO_ROULETTE, Spec
from .wall import WallMaps

SAMPLER = "multijitter"  # at 4 spp about as clean as 16 spp of independent samples
# Principled's specular is 0.08 x F0 of the dielectric: ((1.33 - 1) / (1.33 + 1))² = 0.02.
WATER_SPECULAR = 0.25
LASER_MIN_DEPTH = 3
GUIDES = "albedo:albedo,normal:sh_normal"  # the guide pass's channels


def _bitmap(data: np.ndarray) -> dict:
    import mitsuba as mi

    arr = np.ascontiguousarray(data, dtype=np.float32)
    return {
        "type": "bitmap",
        "bitmap": mi.Bitmap(arr if arr.ndim == 3 else arr[..., None]),
        "raw": True,  # maps are linear already
        "wrap_mode": "repeat",  # u wraps around the pipe
        "filter_type": "bilinear",
    }


def _texture(data: np.ndarray) -> dict | float:
    """A map as a bitmap texture, or as its one value where it holds only one (a brick
    wall's metallic map is all 0): bilinear filtering of a uniform map gives that value
    everywhere, so the image is the same, and the texel fetches are saved (brick-well
    at 1920 × 960, 4 spp: 6.2 → 5.5 s in one measurement)."""
    flat = np.asarray(data, np.float32).reshape(-1, data.shape[2] if data.ndim == 3 else 1)
    first = flat[0]
    if not np.all(flat == first):
        return _bitmap(data)
    if flat.shape[1] == 1:
        return float(first[0])
    return {"type": "rgb", "value": [float(c) for c in first]}


def material_bsdf(maps: WallMaps, specular: float = 0.5) -> dict:
    """Principled BSDF with the atlas maps, bump-mapped by the fine relief, two-sided."""
    principled = {
        "type": "principled",
        "base_color": _texture(maps.albedo),
        "roughness": _texture(maps.roughness),
        "metallic": _texture(maps.metallic),
        "specular": specular,
    }
    # Heights are metres and UVs span the wall in metres, so scale 1 is physical.
    bump = {"type": "bumpmap", "arbitrary": _bitmap(maps.height), "scale": 1.0, "bsdf": principled}
    return {"type": "twosided", "bsdf": bump}


def water_bsdf(maps: WallMaps) -> dict:
    """The water surface's maps on a principled BSDF with water's Fresnel (IOR 1.33)."""
    return material_bsdf(maps, specular=WATER_SPECULAR)


def _mesh(name: str, mesh, bsdf: dict):
    import mitsuba as mi

    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    has_uv = mesh.uv is not None
    out = mi.Mesh(
        name,
        len(mesh.vertices),
        len(mesh.faces),
        props=props,
        has_vertex_normals=mesh.normals is not None,
        has_vertex_texcoords=has_uv,
    )
    params = mi.traverse(out)
    params["vertex_positions"] = mi.Float(mesh.vertices.astype(np.float32).ravel())
    params["faces"] = mi.UInt32(mesh.faces.astype(np.uint32).ravel())
    if mesh.normals is not None:
        params["vertex_normals"] = mi.Float(mesh.normals.astype(np.float32).ravel())
    if has_uv:
        params["vertex_texcoords"] = mi.Float(mesh.uv.astype(np.float32).ravel())
    params.update()
    return out


def _daylight(model: SceneModel) -> dict:
    """An area light over the open start of the pipe (sky seen from inside a shaft)."""
    import mitsuba as mi

    cl = model.centreline
    pts, tan, ups = cl.frames(np.array([0.0]))
    w, h = cl.size(np.array([0.0]))[0]
    right = np.cross(tan[0], ups[0])
    # Mitsuba's rectangle spans [-1, 1]² in local xy and faces local +z: into the pipe.
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = right * w / 2, ups[0] * h / 2, tan[0]
    m[:3, 3] = pts[0] - tan[0] * 1e-4 * max(w, h)
    shape = "disk" if model.spec.pipe.section == "round" else "rectangle"
    radiance = model.spec.environment.daylight
    return {
        "type": shape,
        "to_world": mi.ScalarTransform4f(m.tolist()),
        "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [radiance] * 3}},
    }


def _sensor(model: SceneModel) -> dict:
    stitch = model.spec.probe.camera.stitch
    rig = None if stitch is None else DualFisheye(stitch.baseline, stitch.distance, stitch.blend)
    return _colmap_sensor(model.camera, model.spec.render.spp, rig)


def jittered_count(spp: int) -> int:
    """The sample count the multijitter sampler takes for `spp`: a grid of isqrt(spp)
    columns and as many rows as needed (32 → 5 × 7 = 35). Given that count, Mitsuba does
    not warn once per frame that it rounded up."""
    columns = max(1, math.isqrt(spp))
    return columns * -(-spp // columns)


def _colmap_sensor(cam, spp: int, stitch: DualFisheye | None = None) -> dict:
    return {
        "type": register(cam, stitch),
        "shutter_open": 0.0,
        "shutter_close": 1.0,
        "film": {
            "type": "hdrfilm",
            "width": cam.width,
            "height": cam.height,
            "rfilter": {"type": "box"},
            "pixel_format": "rgb",
        },
        "sampler": {"type": SAMPLER, "sample_count": jittered_count(spp)},
    }


def leds_on(model: SceneModel) -> bool:
    laser = model.spec.probe.laser
    return laser is None or laser.leds


def _lights(model: SceneModel) -> dict:
    """The probe's LEDs (spots) or lamps (points), daylight and the surroundings."""
    spec = model.spec
    d = _leds(spec, len(model.cam_from_leds) if leds_on(model) else 0)
    if spec.environment.daylight > 0:
        d["daylight"] = _daylight(model)
    if spec.environment.ambient > 0:
        # Few paths reach the outside; a low weight keeps light samples on the LEDs.
        d["ambient"] = {
            "type": "constant",
            "radiance": {"type": "rgb", "value": [spec.environment.ambient] * 3},
            "sampling_weight": 0.05,
        }
    return d


def _leds(spec: Spec, count: int) -> dict:
    leds = spec.probe.leds
    colour = {"type": "rgb", "value": [c * leds.intensity for c in leds.colour]}
    cutoff = math.degrees(leds.beam_angle / 2)
    d: dict = {}
    for k in range(count):
        if leds.beam_angle > math.pi:  # a lamp shining all round
            d[f"led{k}"] = {"type": "point", "intensity": colour}
        else:
            # LED-like: brightness falls linearly from the axis to the cone edge.
            d[f"led{k}"] = {
                "type": "spot",
                "intensity": colour,
                "cutoff_angle": cutoff,
                "beam_width": 0.0,
            }
    return d


def _platform(model: SceneModel) -> dict:
    spec = model.spec
    if spec.probe.platform == "none":
        return {}
    grey = {"pole": 0.35, "rope": 0.45, "crawler": 0.04}[spec.probe.platform]
    bsdf = {
        "type": "twosided",
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [grey] * 3}},
    }
    return {"platform": _mesh("platform", platform_mesh(spec, 0.0), bsdf)}


def _laser(model: SceneModel) -> dict:
    las = model.spec.probe.laser
    sheet = emitter_dict(las.opening_angle / 2, sheet_sigma(model.spec), las.power, las.colour)
    return {"laser": sheet}


def scene_dict(model: SceneModel, laser_pass: bool = False) -> dict:
    """The Mitsuba scene description of a scene model (poses are set per frame).

    `laser_pass`: the same scene lit by the probe's laser alone.
    """
    spec = model.spec
    # The laser's light always gets one bounce: its glossy reflections (ghost rings) are
    # part of what an extractor must reject, and a thin stripe seen in a mirror-like wall
    # is sampled well where the LEDs' broad glints would be fireflies.
    depth = max(spec.render.max_depth, LASER_MIN_DEPTH) if laser_pass else spec.render.max_depth
    # Russian roulette from the first bounce halved brick-well's lit pass at its preset
    # 1920 x 960 and 2 spp (2.7-3.3 s to 1.4-2.0 s) for 5 % more error against 256 spp,
    # 1.37x the throughput at equal error (docs/simulator.md); the stripe's ghost rings
    # are all second-bounce light, kept whole.
    rr_depth = NO_ROULETTE if laser_pass else spec.render.roulette_depth
    d: dict = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": depth, "rr_depth": rr_depth},
        "sensor": _sensor(model),
    }
    for surf in model.surfaces:
        bsdf = water_bsdf(surf.maps) if surf.kind == "water" else material_bsdf(surf.maps)
        d[surf.name] = _mesh(surf.name, surf.mesh, bsdf)
    return d | (_laser(model) if laser_pass else _lights(model)) | _platform(model)


class MitsubaScene:
    """A loaded Mitsuba scene of a scene model, with per-frame parameter updates.

    `sensor` replaces our COLMAP sensor by another Mitsuba sensor description (the
    throughput benchmark compares with the built-in perspective camera); its pose is
    then set through its `to_world`.
    """

    def __init__(self, model: SceneModel, sensor: dict | None = None) -> None:
        import mitsuba as mi

        self.model = model
        d = scene_dict(model)
        # The first hit's albedo and normal guide the denoiser. They are rendered in a pass
        # of their own with the radiance's seed and sample count: the same primary rays,
        # so the same guides as the aov integrator wrapping the path tracer gives, at a
        # tenth of the cost (wrapped, the radiance took twice as long: 4.3 s against 1.9 +
        # 0.2 s for brick-well at 1920 × 960, 2 spp; bitwise the same images).
        self._guides = None
        if model.spec.render.denoise != "none":
            self._guides = mi.load_dict({"type": "aov", "aovs": GUIDES})
        self._own_sensor = sensor is None
        if sensor is not None:
            d["sensor"] = sensor
        self._platform = "platform" in d
        self.scene = mi.load_dict(d)
        self.params = mi.traverse(self.scene)
        self.laser = None if model.spec.probe.laser is None else laser_geometry(model.spec)
        self.laser_scene = self.laser_params = None
        if self.laser is not None:
            dl = scene_dict(model, laser_pass=True)
            if sensor is not None:
                dl["sensor"] = sensor
            self.laser_scene = mi.load_dict(dl)
            self.laser_params = mi.traverse(self.laser_scene)
        # With the LEDs off and nothing outside, the first scene would render black.
        self._lit = bool(self.scene.emitters())

    def set_frame(
        self, pose_open: np.ndarray, pose_close: np.ndarray, pose_mid: np.ndarray, s_cam: float
    ) -> None:
        """Move camera, lights and platform to this frame's poses (world_from_cam)."""
        self._set_common(self.params, pose_open, pose_close, pose_mid, s_cam)
        if self.laser_params is not None:
            self._set_common(self.laser_params, pose_open, pose_close, pose_mid, s_cam)
            apex = pose_mid[:3, :3] @ self.laser.apex + pose_mid[:3, 3]
            set_laser_pose(self.laser_params, "laser", apex, pose_mid[:3, :3] @ self.laser.axis)
            self.laser_params.update()
        self._set_leds(pose_mid)
        self.params.update()

    def _set_common(self, params, pose_open, pose_close, pose_mid, s_cam: float) -> None:
        """Camera and platform, which both scenes share."""
        import mitsuba as mi

        if self._own_sensor:
            set_pose(params, "sensor", pose_open, pose_close)
        else:  # Mitsuba's camera frame is OpenCV's with x and y flipped
            m = pose_mid @ np.diag([-1.0, -1.0, 1.0, 1.0])
            params["sensor.to_world"] = mi.AffineTransform4f(m.astype(np.float32))
        if self._platform:
            local = platform_mesh(self.model.spec, s_cam)
            world = local.vertices @ pose_mid[:3, :3].T + pose_mid[:3, 3]
            params["platform.vertex_positions"] = mi.Float(world.astype(np.float32).ravel())

    def _set_leds(self, pose_mid: np.ndarray) -> None:
        import mitsuba as mi

        if not leds_on(self.model):
            return
        lamp = self.model.spec.probe.leds.beam_angle > math.pi
        for k, cam_from_led in enumerate(self.model.cam_from_leds):
            m = pose_mid @ cam_from_led
            if lamp:
                self.params[f"led{k}.position"] = mi.Point3f(*map(float, m[:3, 3]))
            else:
                self.params[f"led{k}.to_world"] = mi.AffineTransform4f(m.astype(np.float32))

    def render(self, seed: int, laser_seed: int | None = None) -> np.ndarray:
        """Radiance image (H, W, 3), float32; the laser's pass (if any) uses `laser_seed`."""
        import mitsuba as mi

        spp = jittered_count(self.model.spec.render.spp)  # as the sensor's sampler has it
        cam = self.model.camera
        out = np.zeros((cam.height, cam.width, 3), np.float32)
        # The renders' tensors are read in place (np.asarray: no copy; np.array copied a
        # 3840 x 1920 frame's radiance and guides in 0.5-1 s), each a new buffer per call.
        if self._lit:
            out = np.asarray(mi.render(self.scene, self.params, seed=seed, spp=spp))
            if self._guides is not None:  # channels: albedo, normal (GUIDES)
                guides = mi.render(
                    self.scene, self.params, integrator=self._guides, seed=seed, spp=spp
                )
                guides = np.asarray(guides)
                out = denoise_radiance(out, guides[..., 0:3], guides[..., 3:6])
        if self.laser_scene is not None:
            seed2 = seed + 1 if laser_seed is None else laser_seed
            img = mi.render(self.laser_scene, self.laser_params, seed=seed2, spp=spp)
            out = out + np.asarray(img)
        return out

    def depth(self, pose: np.ndarray) -> np.ndarray:
        """Distance along each pixel-centre ray to the first surface (m); inf where none."""
        import mitsuba as mi

        dirs, valid = pixel_rays(self.model.camera)
        d = dirs.reshape(-1, 3) @ pose[:3, :3].T
        o = np.broadcast_to(pose[:3, 3], d.shape)
        ray = mi.Ray3f(
            mi.Point3f(*(o.T.astype(np.float32))), mi.Vector3f(*(d.T.astype(np.float32)))
        )
        si = self.scene.ray_intersect(ray)
        t = np.array(si.t, dtype=np.float32).reshape(valid.shape)
        t[~valid | ~np.isfinite(t)] = np.inf
        return t

    def _intersect(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Distance along each ray to the first surface (m); inf where none."""
        import mitsuba as mi

        o = np.broadcast_to(origins, dirs.shape).astype(np.float32)
        ray = mi.Ray3f(mi.Point3f(*o.T), mi.Vector3f(*(dirs.T.astype(np.float32))))
        t = np.array(self.scene.ray_intersect(ray).t, dtype=np.float64)
        t[~np.isfinite(t)] = np.inf
        return t

    def stripe(self, pose: np.ndarray, phi: np.ndarray) -> dict[str, np.ndarray]:
        """The lit curve of the laser at azimuths `phi` for the camera at `pose`.

        points: where each lit ray from the apex first meets a surface (world m; NaN where
        it escapes, e.g. through a hole); pixels: their projection through the true camera
        (COLMAP convention); visible: inside the image and not hidden from the camera.
        """
        rot, centre = pose[:3, :3], pose[:3, 3]
        apex = rot @ self.laser.apex + centre
        dirs = ray_directions(self.laser, phi) @ rot.T
        t = self._intersect(apex, dirs)
        points = apex + np.where(np.isfinite(t), t, np.nan)[:, None] * dirs
        cam_pts = (points - centre) @ rot
        pixels, inside = project_inside(self.model.camera, cam_pts)
        # Hidden if a surface lies between the camera and the point (float32 rays: a
        # tolerance of 10 µm plus 1e-4 of the distance).
        to = points - centre
        dist = np.linalg.norm(to, axis=1)
        seen = np.zeros(len(phi), bool)
        ok = np.isfinite(dist) & inside
        if ok.any():
            hit = self._intersect(centre, to[ok] / dist[ok, None])
            seen[ok] = hit >= dist[ok] * (1 - 1e-4) - 1e-5
        return {"phi": phi, "points": points, "pixels": pixels, "visible": seen}


class BoardScene:
    """The calibration clip's scene: a matte checkerboard before the probe's camera, lit
    by its LEDs and the workshop's light. The camera sits at the origin (world = camera
    frame); `render(cam_from_board, seed)` moves the board."""

    def __init__(self, spec: Spec, camera, texture: np.ndarray, paper: np.ndarray) -> None:
        import mitsuba as mi

        clip = spec.probe.camera.calibration_clip
        # u along the board's x, v along its y: texture row 0 at the paper's lower y.
        lo, hi = paper[0, :2], paper[2, :2]
        uv = ((paper[:, :2] - lo) / (hi - lo)).astype(np.float32)
        self.paper = paper
        mesh = TriMesh(paper, np.array([[0, 2, 1], [0, 3, 2]]), uv=uv)
        bsdf = {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _bitmap(texture)}}
        bsdf["bsdf"]["reflectance"]["wrap_mode"] = "clamp"
        d: dict = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": 2},
            "sensor": _colmap_sensor(camera, clip.spp),
            "board": _mesh("board", mesh, bsdf),
            **_leds(spec, spec.probe.leds.count),
        }
        if clip.ambient > 0:
            d["workshop"] = {
                "type": "constant",
                "radiance": {"type": "rgb", "value": [clip.ambient] * 3},
            }
        self.spp = jittered_count(clip.spp)  # as the sensor's sampler has it
        self.shape = (camera.height, camera.width, 3)
        self.scene = mi.load_dict(d)
        self.params = mi.traverse(self.scene)
        set_pose(self.params, "sensor", np.eye(4), np.eye(4))
        lamp = spec.probe.leds.beam_angle > math.pi
        for k, cam_from_led in enumerate(led_poses(spec.probe)):
            if lamp:
                self.params[f"led{k}.position"] = mi.Point3f(*map(float, cam_from_led[:3, 3]))
            else:
                self.params[f"led{k}.to_world"] = mi.AffineTransform4f(
                    cam_from_led.astype(np.float32)
                )

    def render(self, cam_from_board: np.ndarray, seed: int) -> np.ndarray:
        """Radiance image (H, W, 3), float32, of the board at this pose."""
        import mitsuba as mi

        pts = self.paper @ cam_from_board[:3, :3].T + cam_from_board[:3, 3]
        self.params["board.vertex_positions"] = mi.Float(pts.astype(np.float32).ravel())
        self.params.update()
        img = mi.render(self.scene, self.params, seed=seed, spp=self.spp)
        return np.array(img, dtype=np.float32).reshape(self.shape)
