"""A ray-traced projector and camera looking at a mesh on a turntable.

Physics, per camera pixel (pixel centres, OpenCV convention, lens distortion on both devices):

1. the camera ray of the pixel hits the object (Open3D ray casting, refined in float64,
   :mod:`geometry.raycast`); the hit is the ground truth;
2. a shadow ray from the hit towards the projector's centre decides whether it is lit;
3. the hit is projected into the projector (with its distortion) and the pattern is sampled there,
   bilinearly, from the pattern after the projector's gamma ``(value / 255)^gamma`` and its defocus
   (a Gaussian blur in projector pixels);
4. Lambertian shading: irradiance ``pattern * cos(theta_p) * (r_ref / r_p)^2`` plus uniform ambient,
   times the albedo (a texture evaluated on the object's surface);
5. the sensor: ``signal_electrons`` at albedo 1, full white, head-on at the reference distance, times
   the relative exposure; shot noise (Gaussian with variance equal to the signal), read noise,
   conversion to 8- or 12-bit values, rounding and saturation.

The geometry of a turntable angle (steps 1 and 2) is computed once and cached, so capturing a
sequence costs one texture lookup and one noise draw per image. The projector's defocus may depend
on depth (``projector_focus_mm``): a thin lens focused at that distance blurs a point at distance
``r`` by ``projector_aperture_px * |1 - focus / r|`` projector pixels (the blur circle's radius,
taken as a Gaussian's sigma), on top of the in-focus ``projector_blur_px``. Not modelled: camera
defocus and pixel area integration (each pixel sees the point at its centre, unless supersampled),
interreflections, specular reflection.

:func:`real_rig_optics` gives the radiometry measured on a real recording (SLMaster's plaque in
``shared/data/captures``: 3.4 grey levels of noise at a mean of 110, 8 bits, gamma 2.2, a defocused
projector), for tests that must behave like real data rather than like an ideal sensor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.errors import InputError
from geometry.raycast import RayScene
from rig.camera_model import RigGeometry


@dataclass(frozen=True)
class SimOptics:
    """Radiometry and sensor of the simulated rig.

    Attributes
    ----------
    projector_gamma : float
        The projector's true gamma.
    projector_blur_px : float
        Gaussian defocus of the projector, standard deviation in projector pixels (0 = sharp).
    ambient : float
        Uniform ambient irradiance, as a fraction of the projector's full white head-on.
    signal_electrons : float
        Electrons for albedo 1 under full white, head-on, at ``reference_distance``, exposure 1.
    full_well : float
        Electrons at the top of the output range (saturation).
    read_noise_e : float
        Read noise, electrons RMS.
    bits : int
        Output bit depth: 8 gives uint8 images, 10 to 16 give uint16.
    reference_distance : float
        Distance (mm) from the projector at which ``signal_electrons`` holds.
    supersample : int
        Each camera pixel integrates ``supersample^2`` rays over its area (1: the ray through its
        centre only). Above 1, pixels on a silhouette mix the object and the background, and
        pixels on a depth step mix two depths, as real pixels do (flying pixels).
    projector_focus_mm : float or None
        Distance (mm from the projector) at which it is focused; None: the blur does not depend on
        depth.
    projector_aperture_px : float
        With a focus distance: the defocus blur (sigma, projector pixels) far from the focus, as
        ``projector_aperture_px * |1 - focus / r|`` at distance ``r``.
    """

    projector_gamma: float = 2.2
    projector_blur_px: float = 0.8
    ambient: float = 0.04
    signal_electrons: float = 9000.0
    full_well: float = 10000.0
    read_noise_e: float = 12.0
    bits: int = 8
    reference_distance: float = 440.0
    supersample: int = 1
    projector_focus_mm: float | None = None
    projector_aperture_px: float = 0.0

    def __post_init__(self):
        if int(self.supersample) != self.supersample or self.supersample < 1:
            raise InputError(f"supersample must be a whole number >= 1, got {self.supersample}")
        if self.projector_focus_mm is not None and not self.projector_focus_mm > 0:
            raise InputError(f"projector focus must be a positive distance, got {self.projector_focus_mm}")

    def blur_at(self, distance):
        """Projector blur (Gaussian sigma, projector pixels) at ``distance`` mm from the projector."""
        r = np.asarray(distance, float)
        if self.projector_focus_mm is None:
            return np.full(r.shape, float(self.projector_blur_px))
        defocus = self.projector_aperture_px * np.abs(1.0 - self.projector_focus_mm / r)
        return np.hypot(self.projector_blur_px, defocus)

    @property
    def max_value(self) -> int:
        return (1 << self.bits) - 1

    @property
    def gain(self) -> float:
        """Output units per electron."""
        return self.max_value / self.full_well

    def noise_sigma(self, mean_value):
        """Theoretical noise (output units, without quantisation) at a mean output value."""
        e = np.asarray(mean_value, float) / self.gain
        return self.gain * np.sqrt(np.maximum(e, 0) + self.read_noise_e ** 2)


def real_rig_optics(*, focus_mm: float, aperture_px: float = 6.0, **overrides) -> SimOptics:
    """Optics with a real rig's noise and defocus, focused at ``focus_mm`` from the projector (where the
    exposure is set, too: a full white head-on there gives ``signal_electrons``).

    The sensor is set so that the noise at the grey levels of a well-lit matte object (about 110
    of 255 under the fringes) is the 3.4 levels RMS measured on SLMaster's plaque recording: a
    4,000-electron full well (shot noise 2.7 levels there) and 25 electrons of read noise.
    """
    base = dict(projector_gamma=2.2, projector_blur_px=0.45, ambient=0.03, signal_electrons=3000.0,
                full_well=4000.0, read_noise_e=25.0, bits=8, reference_distance=float(focus_mm),
                projector_focus_mm=float(focus_mm),
                projector_aperture_px=float(aperture_px))
    base.update(overrides)
    return SimOptics(**base)


def default_albedo(points_obj: np.ndarray) -> np.ndarray:
    """A smooth matte texture between about 0.45 and 0.85 on the object's surface."""
    x, y, z = points_obj[:, 0], points_obj[:, 1], points_obj[:, 2]
    return 0.65 + 0.12 * np.sin(x / 11.0) * np.sin(y / 13.0) + 0.08 * np.sin(z / 9.0 + 0.3 * x / 11.0)


@dataclass(frozen=True, eq=False)
class ViewTruth:
    """Ground truth of one turntable angle (maps ``(h, w)`` over the camera image).

    Attributes
    ----------
    hit : bool
        The pixel's ray hits the object.
    lit : bool
        The hit is lit by the projector (not shadowed, facing it, inside its image).
    points_cam : (h, w, 3) float64
        Hit points in the camera frame (NaN where no hit).
    points_obj : (h, w, 3) float64
        The same in the object's frame (the mesh's coordinates).
    depth : float64
        Z of the hit in the camera frame, mm (inf where no hit).
    normals_cam : (h, w, 3) float64
        Shading normals (interpolated vertex normals) facing the camera.
    proj_uv : (h, w, 2) float64
        Where the hit projects in the projector, pixels.
    albedo, shading : float64
        Albedo and the projector's geometric factor ``cos(theta_p) (r_ref / r_p)^2`` (0 where unlit).
    subsamples : tuple of dict
        With supersampling: per sub-pixel ray, ``lit_idx`` (pixel indices lit), ``uv`` (their
        projector coordinates), ``weight`` (albedo times shading there), ``blur`` (the projector's
        blur there) and ``ambient`` (albedo of every pixel's hit, 0 where the ray misses). The
        other fields describe the centre ray.
    proj_distance : (h, w) float64
        Distance of the hit from the projector's centre, mm (NaN where no hit).
    """

    angle: float
    hit: np.ndarray
    lit: np.ndarray
    points_cam: np.ndarray
    points_obj: np.ndarray
    depth: np.ndarray
    normals_cam: np.ndarray
    proj_uv: np.ndarray
    albedo: np.ndarray
    shading: np.ndarray
    subsamples: tuple = ()
    proj_distance: np.ndarray | None = None


def _vertex_normals(V, F):
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area-weighted
    vn = np.zeros_like(V)
    for k in range(3):
        np.add.at(vn, F[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


class StructuredLightSim:
    """Renders what the camera sees of a mesh on the turntable under any projected image.

    Parameters
    ----------
    V : (n, 3) float
        The object in its own frame, millimetres.
    F : (m, 3) int
    rig : RigGeometry
    optics : SimOptics
    albedo : float or callable
        Constant albedo, or a function of object-frame points ``(k, 3) -> (k,)``.
    turntable_from_object : (4, 4) float, optional
        Placement of the object on the turntable (identity: the mesh's coordinates are the turntable
        frame).
    """

    def __init__(self, V, F, rig: RigGeometry, optics: SimOptics = SimOptics(), albedo=default_albedo,
                 turntable_from_object=None):
        self.V = np.asarray(V, float)
        self.F = np.asarray(F, np.int64)
        self.rig = rig
        self.optics = optics
        self.albedo = albedo
        self.T_tt_obj = np.eye(4) if turntable_from_object is None else np.asarray(turntable_from_object, float)
        self._scene = RayScene(self.V, self.F)  # object frame: rays are moved, not the mesh
        self._vn = _vertex_normals(self.V, self.F)
        self._cache: dict = {}

    # -- geometry ---------------------------------------------------------------------------------
    def cam_from_object(self, angle: float):
        """``(R, t)`` with ``X_cam = R @ X_obj + t`` at turntable ``angle`` (radians)."""
        R_ct, t_ct = self.rig.cam_from_turntable(angle)
        R = R_ct @ self.T_tt_obj[:3, :3]
        t = R_ct @ self.T_tt_obj[:3, 3] + t_ct
        return R, t

    def _trace(self, angle: float, d_cam: np.ndarray) -> dict:
        """Trace camera rays ``d_cam`` (n, 3), camera frame, to the object and towards the projector."""
        proj = self.rig.projector
        R, t = self.cam_from_object(angle)
        # Rays in the object frame: origin = camera centre, directions rotated.
        o_obj = -R.T @ t
        d_obj = d_cam @ R  # R^T d for each row
        s, fid, bary = self._scene.cast(o_obj[None, :], d_obj)
        hit = fid >= 0
        n_pix = len(d_cam)
        hi = np.flatnonzero(hit)
        # everything below works on the hits only, then is scattered into full arrays once
        dh = d_obj[hi]
        Ph = o_obj + s[hi, None] * dh
        Pc = Ph @ R.T + t
        Fh = self.F[fid[hi]]
        b1, b2 = bary[hi, 0:1], bary[hi, 1:2]
        n_obj = (1 - b1 - b2) * self._vn[Fh[:, 0]] + b1 * self._vn[Fh[:, 1]] + b2 * self._vn[Fh[:, 2]]
        n_obj /= np.linalg.norm(n_obj, axis=1, keepdims=True)
        n_obj[np.einsum("ij,ij->i", n_obj, dh) > 0] *= -1  # shading normals face the camera
        # Projector: where each hit lands, whether it faces the projector, shadow rays.
        C_p_obj = R.T @ (self.rig.projector_center_cam - t)
        to_p = C_p_obj - Ph
        r_p = np.linalg.norm(to_p, axis=1)
        l_dir = to_p / r_p[:, None]
        cos_p = np.einsum("ij,ij->i", n_obj, l_dir)
        uvh = proj.project(self.rig.cam_to_proj(Pc))
        pw, ph = proj.size
        inside = (uvh[:, 0] >= -0.5) & (uvh[:, 0] <= pw - 0.5) & (uvh[:, 1] >= -0.5) & (uvh[:, 1] <= ph - 0.5)
        lit_h = (cos_p > 1e-3) & inside
        cand = np.flatnonzero(lit_h)
        if cand.size:
            eps = 1e-3
            blocked = self._scene.occluded(Ph[cand] + eps * l_dir[cand], l_dir[cand], r_p[cand] - 2 * eps)
            lit_h[cand[blocked]] = False
        if callable(self.albedo):
            alb_h = np.clip(self.albedo(Ph), 0, 1)
        else:
            alb_h = np.full(len(hi), float(self.albedo))

        def full(values, fill, width=None):
            out = np.full((n_pix,) if width is None else (n_pix, width), fill, dtype=np.asarray(values).dtype)
            out[hi] = values
            return out

        return {"hit": hit, "lit": full(lit_h, False), "P_obj": full(Ph, np.nan, 3), "P_cam": full(Pc, np.nan, 3),
                "N_cam": full(n_obj @ R.T, np.nan, 3), "uv": full(uvh, np.nan, 2),
                "shading": full(np.where(lit_h, cos_p * (self.optics.reference_distance / r_p) ** 2, 0.0), 0.0),
                "albedo": full(alb_h.astype(float), 0.0), "r_p": full(r_p, np.nan)}

    def truth(self, angle: float) -> ViewTruth:
        """Ground truth at a turntable angle (cached: the last two angles are kept)."""
        key = round(float(angle), 12)
        if key in self._cache:
            return self._cache[key]
        cam = self.rig.camera
        w, h = cam.size
        c = self._trace(angle, cam.pixel_rays.reshape(-1, 3))
        subsamples = []
        k = int(self.optics.supersample)
        if k > 1:
            jj, ii = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
            for dy in (np.arange(k) + 0.5) / k - 0.5:
                for dx in (np.arange(k) + 0.5) / k - 0.5:
                    px = np.stack([jj.ravel() + dx, ii.ravel() + dy], axis=1)
                    sub = self._trace(angle, cam.rays(px))
                    idx = np.flatnonzero(sub["lit"])
                    subsamples.append({"lit_idx": idx, "uv": sub["uv"][idx],
                                       "weight": (sub["shading"][idx] * sub["albedo"][idx]).astype(np.float32),
                                       "blur": self.optics.blur_at(sub["r_p"][idx]).astype(np.float32),
                                       "ambient": np.where(sub["hit"], sub["albedo"], 0.0).astype(np.float32)})
        depth = np.where(c["hit"], c["P_cam"][:, 2], np.inf)
        view = ViewTruth(angle=float(angle), hit=c["hit"].reshape(h, w), lit=c["lit"].reshape(h, w),
                         points_cam=c["P_cam"].reshape(h, w, 3), points_obj=c["P_obj"].reshape(h, w, 3),
                         depth=depth.reshape(h, w), normals_cam=c["N_cam"].reshape(h, w, 3),
                         proj_uv=c["uv"].reshape(h, w, 2), albedo=c["albedo"].reshape(h, w),
                         shading=c["shading"].reshape(h, w), subsamples=tuple(subsamples),
                         proj_distance=c["r_p"].reshape(h, w))
        if len(self._cache) >= 2:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = view
        return view

    # -- radiometry -------------------------------------------------------------------------------
    def projector_light(self, pattern: np.ndarray, blur_px: float | None = None) -> np.ndarray:
        """Linear light of a projector image after gamma and a Gaussian defocus of ``blur_px``
        projector pixels (default: the in-focus ``projector_blur_px``), ``(ph, pw)`` float32 in [0, 1]."""
        pw, ph = self.rig.projector.size
        pattern = np.asarray(pattern)
        if pattern.ndim == 3:
            pattern = pattern.mean(axis=2)
        if pattern.shape != (ph, pw):
            raise InputError(f"projector image is {pattern.shape[::-1]} (w, h), the projector is {pw}x{ph}")
        scale = 255.0 if pattern.dtype == np.uint8 else 1.0
        value = np.clip(pattern.astype(np.float32) / np.float32(scale), 0, 1)
        light = value ** np.float32(self.optics.projector_gamma)
        blur = self.optics.projector_blur_px if blur_px is None else float(blur_px)
        if blur > 0:
            import cv2
            light = cv2.GaussianBlur(light, (0, 0), blur, borderType=cv2.BORDER_REPLICATE)
        return light

    def _light_sampler(self, pattern):
        """``sample(uv, blur)``: the pattern's light at projector points ``uv`` (n, 2) under a
        per-point blur (n,). A depth-dependent defocus is rendered at a ladder of blur levels (a
        factor 1.25 apart) and interpolated between the two levels around each point's blur."""
        if self.optics.projector_focus_mm is None:
            light = self.projector_light(pattern)
            return lambda uv, blur: self._sample(light, uv)
        cache = {}

        def level(k):
            if k not in cache:
                cache[k] = self.projector_light(pattern, self._blur_base * 1.25 ** k)
            return cache[k]

        def sample(uv, blur):
            out = np.empty(len(uv), np.float32)
            if not len(uv):
                return out
            pos = np.log(np.maximum(blur, self._blur_base) / self._blur_base) / np.log(1.25)
            k0 = np.floor(pos).astype(np.int64)
            frac = (pos - k0).astype(np.float32)
            for k in np.unique(k0):
                sel = np.flatnonzero(k0 == k)
                a = self._sample(level(int(k)), uv[sel])
                b = self._sample(level(int(k) + 1), uv[sel])
                out[sel] = a + (b - a) * frac[sel]
            return out

        return sample

    @property
    def _blur_base(self) -> float:
        return max(float(self.optics.projector_blur_px), 0.3)

    def _sample(self, light: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Bilinear samples of ``light`` at ``uv`` (n, 2), clamped at the border."""
        ph, pw = light.shape
        u = np.clip(uv[:, 0], 0, pw - 1)
        v = np.clip(uv[:, 1], 0, ph - 1)
        u0 = np.minimum(np.floor(u).astype(np.int64), pw - 2)
        v0 = np.minimum(np.floor(v).astype(np.int64), ph - 2)
        fu = (u - u0).astype(np.float32)
        fv = (v - v0).astype(np.float32)
        flat = light.ravel()
        i00 = v0 * pw + u0
        top = flat[i00] * (1 - fu) + flat[i00 + 1] * fu
        bot = flat[i00 + pw] * (1 - fu) + flat[i00 + pw + 1] * fu
        return top * (1 - fv) + bot * fv

    def expected(self, pattern: np.ndarray, angle: float, *, exposure: float = 1.0) -> np.ndarray:
        """Noise-free camera image (output units, float32, not clipped) for a projector image."""
        view = self.truth(angle)
        h, w = view.hit.shape
        sample = self._light_sampler(pattern)
        amb = np.float32(self.optics.ambient)
        if view.subsamples:
            e = np.zeros(h * w, np.float32)
            for sub in view.subsamples:
                e += amb * sub["ambient"]
                if sub["lit_idx"].size:
                    e[sub["lit_idx"]] += sample(sub["uv"], sub["blur"]) * sub["weight"]
            e /= np.float32(len(view.subsamples))
        else:
            idx = np.flatnonzero(view.lit.ravel())
            irr = np.zeros(h * w, np.float32)
            if idx.size:
                blur = self.optics.blur_at(view.proj_distance.ravel()[idx])
                irr[idx] = sample(view.proj_uv.reshape(-1, 2)[idx], blur) * \
                    view.shading.ravel()[idx].astype(np.float32)
            irr[view.hit.ravel()] += amb
            e = irr * view.albedo.ravel().astype(np.float32)
        e *= np.float32(self.optics.signal_electrons * exposure)
        return (e * np.float32(self.optics.gain)).reshape(h, w)

    def render(self, pattern: np.ndarray, angle: float, *, exposure: float = 1.0, rng=None) -> np.ndarray:
        """What the camera captures: ``(h, w)`` uint8 (8 bits) or uint16, with noise and saturation."""
        rng = np.random.default_rng() if rng is None else rng
        o = self.optics
        mean_e = self.expected(pattern, angle, exposure=exposure) / np.float32(o.gain)
        sigma = np.sqrt(np.maximum(mean_e, 0) + np.float32(o.read_noise_e ** 2))
        e = mean_e + sigma * rng.standard_normal(mean_e.shape, dtype=np.float32)
        value = np.clip(np.rint(e * np.float32(o.gain)), 0, o.max_value)
        return value.astype(np.uint8 if o.bits <= 8 else np.uint16)

    def render_sequence(self, patterns, angle: float, *, exposure: float = 1.0, rng=None) -> np.ndarray:
        """Render every projector image of ``patterns`` (k, ph, pw): ``(k, h, w)``."""
        rng = np.random.default_rng() if rng is None else rng
        return np.stack([self.render(p, angle, exposure=exposure, rng=rng) for p in patterns])


class SimProjector:
    """The simulated projector (``rig.devices.Projector``): remembers the image it shows."""

    def __init__(self, size=(1280, 800)):
        self._size = (int(size[0]), int(size[1]))
        w, h = self._size
        self.image = np.zeros((h, w), np.uint8)
        self.shown = 0
        self._closed = False

    @property
    def size(self) -> tuple:
        return self._size

    def show(self, image) -> None:
        from geometry.errors import DeviceError
        from rig.devices import check_projector_image

        if self._closed:
            raise DeviceError("the simulated projector is closed")
        image = check_projector_image(image, self._size)
        self.image = image.mean(axis=2).astype(np.uint8) if image.ndim == 3 else image.copy()
        self.shown += 1

    def close(self) -> None:
        self._closed = True


class SimCamera:
    """The simulated camera (``rig.devices.Camera``): renders what the projector shows onto the
    object at the turntable's angle.

    Parameters
    ----------
    sim : StructuredLightSim
    projector : SimProjector
    turntable : sim.turntable_sim.SimTurntable or None
        None: the object stands still at angle 0.
    rng : numpy.random.Generator, optional
    nominal_exposure_ms : float
        Exposure at which the optics' ``signal_electrons`` hold.
    """

    def __init__(self, sim: StructuredLightSim, projector: SimProjector, turntable=None, *, rng=None,
                 nominal_exposure_ms: float = 20.0):
        self.sim = sim
        self.projector = projector
        self.turntable = turntable
        self.rng = np.random.default_rng() if rng is None else rng
        self.nominal_exposure_ms = float(nominal_exposure_ms)
        self.exposure_ms = self.nominal_exposure_ms
        self._closed = False

    @property
    def size(self) -> tuple:
        return tuple(self.sim.rig.camera.size)

    @property
    def full_scale(self) -> int:
        """The saturation level of its images (255 for 8 bits, 4095 for 12)."""
        return self.sim.optics.max_value

    def set_exposure(self, exposure_ms: float) -> None:
        from geometry.errors import InputError

        if not exposure_ms > 0:
            raise InputError(f"exposure must be positive, got {exposure_ms} ms")
        self.exposure_ms = float(exposure_ms)

    def capture(self) -> np.ndarray:
        from geometry.errors import DeviceError

        if self._closed:
            raise DeviceError("the simulated camera is closed")
        angle = 0.0 if self.turntable is None else self.turntable.true_angle
        return self.sim.render(self.projector.image, angle, exposure=self.exposure_ms / self.nominal_exposure_ms,
                               rng=self.rng)

    def close(self) -> None:
        self._closed = True
