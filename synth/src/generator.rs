//! The frame generator: subjects, clips, posing, skinning, rendering, ground truth.
//!
//! Contract:
//! - A run of `frames` frames over `subjects` subjects is cut into one contiguous clip
//!   per subject (subject `k` gets frames `k*N/K .. (k+1)*N/K`), so a subject's frames
//!   form a smooth sequence at `fps`. Subject `k` of a run is the population member
//!   `first_subject + k` of the split (see [`super::appearance`]).
//! - Everything random comes from streams derived from `(seed, split, subject)` and,
//!   for what only changes the look (scene, lights, sensor, noise, clothing), the style;
//!   the output depends on nothing else (no threads, no hash maps, no clocks), so equal
//!   arguments give byte-identical recordings, and the two styles give the same ground
//!   truth (pose, shape, jittered mount) in a different look.
//! - Per frame, in this order: the pose prior gives the world pose; the joint decoder's
//!   forward kinematics give the head frame; the mount gives `cam_from_model =
//!   (model_from_head * head_from_cam)^-1`; the ground truth is re-expressed in the
//!   camera frame (`R_0^cam = R_cam_from_model R_0`, `transl = J_0^cam - J_0^rest`, so
//!   `SMPL(betas, pose) + transl = joints_in_cam`); the body is skinned once, straight
//!   into the camera frame; the floor is put under the lowest vertex; the body is
//!   rasterised, the scene ray cast behind (and, for the table and held object, in front
//!   of) it, and the sensor exposes the result.
//! - No allocation per frame: every buffer lives in the [`Generator`] (per clip: the
//!   path pre-roll of the scene).

use f2m_runtime::lens::Calibration;
use f2m_runtime::recording::{gt_flags, GroundTruth};
use f2m_runtime::smpl::rotation::mat3_to_axis_angle;
use f2m_runtime::smpl::{BodyModel, HEAD_JOINT, NUM_JOINTS};
use glam::{Affine3A, Mat3, Vec2, Vec3};

use super::appearance::{albedo, Split, Subject};
use super::camera::{convert, ExactLens, FastLens, OutFormat, Sensor, SensorScratch};
use super::mount::{MountJitter, MountParams};
use super::pose::{euler_to_mat3, j, Activity, Clip};
use super::raster::{draw_mesh, Canvas, DrawStats, Light, MeshScratch, RasterParams};
use super::rng::{derive, Pcg32};
use super::scene::{render_near, Blob, Capsule, FrameView, NearThing, Rays, Scene};
use super::style::{LightRig, Style};

/// Body segments that cast the key light's shadow on the floor: joints and radius (m).
const SHADOW_SEGMENTS: [(usize, usize, f32); 15] = [
    (j::PELVIS, j::SPINE3, 0.15),
    (j::SPINE3, j::NECK, 0.1),
    (j::HEAD, j::HEAD, 0.1),
    (j::L_HIP, j::L_KNEE, 0.075),
    (j::R_HIP, j::R_KNEE, 0.075),
    (j::L_KNEE, j::L_ANKLE, 0.055),
    (j::R_KNEE, j::R_ANKLE, 0.055),
    (j::L_ANKLE, j::L_FOOT, 0.05),
    (j::R_ANKLE, j::R_FOOT, 0.05),
    (j::L_SHOULDER, j::L_ELBOW, 0.05),
    (j::R_SHOULDER, j::R_ELBOW, 0.05),
    (j::L_ELBOW, j::L_WRIST, 0.04),
    (j::R_ELBOW, j::R_WRIST, 0.04),
    (j::L_WRIST, j::L_HAND, 0.045),
    (j::R_WRIST, j::R_HAND, 0.045),
];

/// Why the generator failed.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error(
        "body model: {0} vertices but the skinning weights list {1} (expected the same count)"
    )]
    Weights(usize, usize),
    #[error("skinning subject {subject}: {source}")]
    Skin {
        subject: u32,
        source: f2m_runtime::smpl::SkinError,
    },
    #[error("decoding joints of subject {subject}: {source}")]
    Decode {
        subject: u32,
        source: f2m_runtime::smpl::DecodeError,
    },
    #[error("image size {width}x{height}: expected both at least 16 and an even width for YUYV")]
    Size { width: usize, height: usize },
}

/// What to generate.
#[derive(Clone, Debug)]
pub struct Config {
    pub frames: u32,
    pub seed: u64,
    pub split: Split,
    pub subjects: u32,
    pub first_subject: u32,
    pub fps: f32,
    pub format: OutFormat,
    /// Which randomisation families (lighting, clothing patterns, backgrounds).
    pub style: Style,
}

/// Per-frame facts besides the image and ground truth.
#[allow(dead_code)] // read by tests and benches
#[derive(Clone, Copy, Debug)]
pub struct FrameInfo {
    pub subject: u32,
    pub frame_in_clip: u32,
    pub activity: Activity,
    pub stats: DrawStats,
}

struct ClipState {
    subject: Subject,
    clip: Clip,
    scene: Scene,
    sensor: Sensor,
    rig: LightRig,
    jitter: MountJitter,
    near: Option<NearThing>,
    /// The hand holding the scene's object (SMPL joint 22 or 23).
    held_hand: usize,
    rest_joints_m: [Vec3; NUM_JOINTS],
    seed: u64,
}

/// The renderer and its buffers for one body model, lens and image size.
pub struct Generator<'a> {
    body: &'a BodyModel,
    calib: &'a Calibration,
    cfg: Config,
    width: usize,
    height: usize,
    fast: FastLens,
    rays: Rays,
    theta2: Vec<f32>,
    canvas: Canvas,
    scratch: MeshScratch,
    sensor_scratch: SensorScratch,
    params: RasterParams,
    faces: Vec<[u32; 3]>,
    dominant: Vec<u8>,
    verts: Vec<Vec3>,
    albedo: Vec<[f32; 3]>,
    box_masks: Vec<u32>,
    rgb8: Vec<u8>,
    out: Vec<u8>,
    path: Vec<[f32; 2]>,
    state: Option<ClipState>,
    last_gt: GroundTruth,
}

impl<'a> Generator<'a> {
    /// `weights` are the body model's skinning weights, `(V, 24)` row-major (they pick
    /// each vertex's body part for clothing).
    pub fn new(
        body: &'a BodyModel,
        weights: &[f64],
        calib: &'a Calibration,
        cfg: Config,
    ) -> Result<Self, SynthError> {
        let (width, height) = (calib.width_px as usize, calib.height_px as usize);
        if width < 16 || height < 16 || (cfg.format == OutFormat::Yuyv && width % 2 != 0) {
            return Err(SynthError::Size { width, height });
        }
        let nv = body.num_vertices();
        if weights.len() != nv * NUM_JOINTS {
            return Err(SynthError::Weights(nv, weights.len() / NUM_JOINTS));
        }
        let dominant: Vec<u8> = weights
            .chunks_exact(NUM_JOINTS)
            .map(|w| {
                let mut best = 0;
                for (k, &x) in w.iter().enumerate() {
                    if x > w[best] {
                        best = k;
                    }
                }
                best as u8
            })
            .collect();
        // Outward counter-clockwise winding is what the rasteriser culls with: check the
        // rest mesh's signed volume and flip the faces if the model winds the other way.
        let tv = body.template_m();
        let vol: f64 = body
            .faces()
            .iter()
            .map(|f| {
                let (a, b, c) = (tv[f[0] as usize], tv[f[1] as usize], tv[f[2] as usize]);
                f64::from(a.dot(b.cross(c)))
            })
            .sum();
        let faces: Vec<[u32; 3]> = body
            .faces()
            .iter()
            .map(|f| if vol >= 0.0 { *f } else { [f[0], f[2], f[1]] })
            .collect();

        let rays = Rays::new(&ExactLens(&calib.lens), width, height);
        let max_theta = calib.lens.max_theta_rad() as f32;
        let theta2 = rays
            .dirs
            .iter()
            .map(|r| {
                let t = r.z.clamp(-1.0, 1.0).acos() / max_theta;
                t * t
            })
            .collect();
        let bpp = cfg.format.bytes_per_pixel();
        Ok(Self {
            body,
            calib,
            width,
            height,
            fast: FastLens::new(&calib.lens),
            rays,
            theta2,
            canvas: Canvas::new(width, height),
            scratch: MeshScratch::new(nv),
            sensor_scratch: SensorScratch::new(width, height),
            params: RasterParams {
                near_m: 0.03,
                max_extent_px: (width.max(height) / 3) as f32,
                smooth: false,
            },
            faces,
            dominant,
            verts: vec![Vec3::ZERO; nv],
            albedo: vec![[0.0; 3]; nv],
            box_masks: Vec::new(),
            rgb8: vec![0; width * height * 3],
            out: vec![0; width * height * bpp],
            path: Vec::new(),
            state: None,
            last_gt: GroundTruth::default(),
            cfg,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    #[allow(dead_code)] // API for tests and benches
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// First frame and frame count of run-local subject `k`.
    pub fn clip_range(&self, k: u32) -> (u32, u32) {
        let (n, kk) = (
            u64::from(self.cfg.frames),
            u64::from(self.cfg.subjects.max(1)),
        );
        let start = (u64::from(k) * n / kk) as u32;
        let end = ((u64::from(k) + 1) * n / kk) as u32;
        (start, end - start)
    }

    /// Start the clip of run-local subject `k` (`frames` frames long).
    pub fn start_clip(&mut self, k: u32, frames: u32) -> Result<(), SynthError> {
        let index = self.cfg.first_subject + k;
        let subject = Subject::new(self.cfg.split, index, self.cfg.style);
        // Motion and mount jitter (the ground truth) come from `base`, everything that
        // only changes the look from `seed`, which also depends on the style: the two
        // styles render the same frames' ground truth in a different look.
        let base = derive(
            self.cfg.seed,
            0x5EED_0000 + self.cfg.split.code(),
            u64::from(index),
        );
        let seed = derive(base, 0x57_11E, self.cfg.style.code());
        let clip = Clip::new(Pcg32::new(derive(base, 1, 0)));
        let jitter = MountJitter::draw(&mut Pcg32::new(derive(base, 5, 0)));
        // Shading of the body: smooth (Gouraud) in 60% of the clips, flat otherwise.
        self.params.smooth = Pcg32::new(derive(seed, 6, 0)).chance(0.6);

        // Pre-roll the motion for the walked path, so the room fits around it.
        let mut pre = Clip::new(Pcg32::new(derive(base, 1, 0)));
        self.path.clear();
        let mut heading0 = 0.0;
        for f in 0..frames.max(1) {
            let s = pre.sample(f as f32 / self.cfg.fps);
            if f == 0 {
                heading0 = s.heading_rad;
            }
            self.path.push(s.path_xz_m);
        }
        let scene = Scene::draw(
            &mut Pcg32::new(derive(seed, 2, 0)),
            &self.path,
            heading0,
            self.cfg.style,
        );
        let mut lrng = Pcg32::new(derive(seed, 3, 0));
        let sensor = Sensor::draw(&mut lrng);
        let rig = LightRig::draw(&mut lrng, self.cfg.style);
        let held_hand = if lrng.chance(0.5) {
            j::L_HAND
        } else {
            j::R_HAND
        };
        let near = NearThing::draw(
            &mut lrng,
            frames as f32 / self.cfg.fps,
            self.calib.lens.max_theta_rad() as f32,
        );

        // The subject's rest mesh, for clothing.
        let rot = [Mat3::IDENTITY; NUM_JOINTS];
        let mut rest_joints_m = [Vec3::ZERO; NUM_JOINTS];
        self.body
            .skin(
                &subject.betas,
                &rot,
                Vec3::ZERO,
                &mut self.verts,
                &mut rest_joints_m,
            )
            .map_err(|source| SynthError::Skin {
                subject: subject.id,
                source,
            })?;
        let salt = (subject.identity_seed >> 32) as u32;
        for ((a, &p), &d) in self
            .albedo
            .iter_mut()
            .zip(self.verts.iter())
            .zip(self.dominant.iter())
        {
            let region = subject.region(usize::from(d), p, &rest_joints_m);
            *a = albedo(subject.material(region), p, salt ^ region as u32);
        }
        self.state = Some(ClipState {
            subject,
            clip,
            scene,
            sensor,
            rig,
            jitter,
            near,
            held_hand,
            rest_joints_m,
            seed,
        });
        Ok(())
    }

    /// The sensor settings of the current clip.
    #[allow(dead_code)] // API for tests and benches
    pub fn sensor(&self) -> Option<&Sensor> {
        self.state.as_ref().map(|s| &s.sensor)
    }

    /// Whether the current clip has a near occluder.
    #[allow(dead_code)] // API for tests and benches
    pub fn has_near_thing(&self) -> bool {
        self.state.as_ref().is_some_and(|s| s.near.is_some())
    }

    /// The subject of the current clip.
    #[allow(dead_code)] // API for tests and benches
    pub fn subject(&self) -> Option<&Subject> {
        self.state.as_ref().map(|s| &s.subject)
    }

    /// Render frame `frame_in_clip` of the current clip (frames in order). Returns the
    /// payload in the configured format; the ground truth is in [`Self::ground_truth`],
    /// the exposed RGB8 image in [`Self::rgb8`].
    pub fn render(&mut self, frame_in_clip: u32) -> Result<FrameInfo, SynthError> {
        let Some(st) = self.state.as_mut() else {
            return Ok(FrameInfo {
                subject: 0,
                frame_in_clip,
                activity: Activity::Stand,
                stats: DrawStats::default(),
            });
        };
        let subject_id = st.subject.id;
        let t_s = frame_in_clip as f32 / self.cfg.fps;
        let sample = st.clip.sample(t_s);

        // World-aligned body pose (model frame: world axes, root at the rest pelvis).
        let mut rot = [Mat3::IDENTITY; NUM_JOINTS];
        for (r, e) in rot.iter_mut().zip(sample.angles.iter()) {
            *r = euler_to_mat3(*e);
        }
        rot[0] = Mat3::from_rotation_y(sample.heading_rad) * rot[0];
        let decoder = self.body.joint_decoder();
        let mut joints_model = [Vec3::ZERO; NUM_JOINTS];
        let mut frames_model = [Affine3A::IDENTITY; NUM_JOINTS];
        decoder
            .decode_joints_and_frames(
                &st.subject.betas,
                &rot,
                &mut joints_model,
                &mut frames_model,
            )
            .map_err(|source| SynthError::Decode {
                subject: subject_id,
                source,
            })?;

        // The camera: cam_from_model from the posed head frame and this frame's mount
        // (the subject's, jittered).
        let mount = st.jitter.apply(&st.subject.mount, t_s);
        let head_from_cam = mount.head_from_cam();
        let model_from_cam = frames_model[HEAD_JOINT] * head_from_cam;
        let cam_from_model = model_from_cam.inverse();
        let r_cm = Mat3::from(cam_from_model.matrix3);

        // Ground-truth parameters in the camera frame.
        let mut rot_cam = rot;
        rot_cam[0] = r_cm * rot[0];
        let j0_cam = cam_from_model.transform_point3(joints_model[0]);
        let transl_cam = j0_cam - st.rest_joints_m[0];
        let mut joints_cam = [Vec3::ZERO; NUM_JOINTS];
        self.body
            .skin(
                &st.subject.betas,
                &rot_cam,
                transl_cam,
                &mut self.verts,
                &mut joints_cam,
            )
            .map_err(|source| SynthError::Skin {
                subject: subject_id,
                source,
            })?;

        // The floor under the lowest vertex; the world is the model frame shifted.
        let offset = world_offset(&self.verts, r_cm, &model_from_cam, joints_model[0], sample.path_xz_m);
        let world_from_model = Affine3A::from_translation(offset);
        let cam_from_world = cam_from_model * world_from_model.inverse();

        let blobs = contact_shadows(&joints_model, offset);
        // The held object: in the hand's frame, out along the hand and under the palm.
        let held_from_world = st.scene.held.map(|(size, _)| {
            let side = if st.held_hand == j::L_HAND { 1.0 } else { -1.0 };
            let local =
                Affine3A::from_translation(Vec3::new(side * 0.04, -0.5 * size.y - 0.015, 0.0));
            (world_from_model * frames_model[st.held_hand] * local).inverse()
        });

        let (shadows, n_shadows) = key_light_shadows(&st.rig, &joints_model, offset);

        // Draw: body first, then the scene where it is nearer, then anything at the lens.
        let light = Light::from_rig(&st.rig, r_cm);
        self.canvas.clear();
        let stats = draw_mesh(
            &mut self.canvas,
            &self.fast,
            &self.params,
            &self.verts,
            &self.albedo,
            &self.faces,
            &light,
            &mut self.scratch,
        );
        let view = FrameView {
            cam_from_world,
            light: Light::from_rig(&st.rig, Mat3::IDENTITY),
            blobs: &blobs,
            shadows: &shadows[..n_shadows],
            shadow_strength: st.rig.shadow_strength,
            held_from_world,
        };
        st.scene
            .render(&self.rays, &view, &mut self.canvas, &mut self.box_masks);
        if let Some(spheres) = st
            .near
            .as_ref()
            .and_then(|n| n.at(t_s, self.calib.lens.max_theta_rad() as f32))
        {
            let colour = st.near.map(|n| n.colour).unwrap_or([0.0; 3]);
            render_near(&self.rays, &spheres, colour, &light, &mut self.canvas);
        }
        let mut nrng = Pcg32::new(derive(st.seed, 4, u64::from(frame_in_clip)));
        st.sensor.expose(
            &mut self.canvas.rgb,
            &self.rays,
            &self.theta2,
            &mut nrng,
            &mut self.sensor_scratch,
            &mut self.rgb8,
        );
        convert(&self.rgb8, self.width, self.cfg.format, &mut self.out);

        self.last_gt = ground_truth(
            &self.calib,
            (self.width, self.height),
            (subject_id, &st.subject.betas),
            (&rot_cam, transl_cam, &joints_cam),
            &mount,
        );
        Ok(FrameInfo {
            subject: subject_id,
            frame_in_clip,
            activity: sample.activity,
            stats,
        })
    }

    /// The last frame's payload in the configured format.
    pub fn payload(&self) -> &[u8] {
        &self.out
    }
    /// The last frame's exposed RGB8 image.
    pub fn rgb8(&self) -> &[u8] {
        &self.rgb8
    }
    /// The last frame's ground truth.
    pub fn ground_truth(&self) -> &GroundTruth {
        &self.last_gt
    }
    /// The last frame's posed vertices in the camera frame.
    #[allow(dead_code)] // API for tests and benches
    pub fn vertices_in_cam_m(&self) -> &[Vec3] {
        &self.verts
    }
}

/// A frame's ground truth: the pose and joints in the camera frame, the 2D joints through
/// the exact (f64) lens with the in-image mask, and the frame's mount.
fn ground_truth(
    calib: &Calibration,
    (width, height): (usize, usize),
    (subject_id, betas): (u32, &[f32; 10]),
    (rot_cam, transl_cam, joints_cam): (&[Mat3; NUM_JOINTS], Vec3, &[Vec3; NUM_JOINTS]),
    mount: &MountParams,
) -> GroundTruth {
    let mut gt = GroundTruth {
        flags: gt_flags::MOUNT_KNOWN,
        subject_id,
        betas: *betas,
        ..GroundTruth::default()
    };
    for (i, r) in rot_cam.iter().enumerate() {
        // A rendered pose is a rotation; a degenerate one is written as no rotation.
        gt.pose_axis_angle[i] = mat3_to_axis_angle(*r).unwrap_or(Vec3::ZERO).to_array();
    }
    gt.transl_m = transl_cam.to_array();
    let mut in_image = 0u32;
    for (i, jc) in joints_cam.iter().enumerate() {
        gt.joints_in_cam_m[i] = jc.to_array();
        match calib.lens.project(*jc) {
            Some(px) => {
                gt.joints_2d_px[i] = px.to_array();
                if px.x >= 0.0
                    && px.y >= 0.0
                    && px.x < width as f32
                    && px.y < height as f32
                {
                    in_image |= 1 << i;
                }
            }
            None => gt.joints_2d_px[i] = [f32::NAN; 2],
        }
    }
    gt.in_image = in_image;
    gt.visible = in_image;
    let cfh = mount.cam_from_head();
    let m = Mat3::from(cfh.matrix3);
    for (r, row) in gt.cam_from_head.iter_mut().enumerate() {
        let rr = m.row(r);
        *row = [rr.x, rr.y, rr.z, cfh.translation[r]];
    }
    gt
}

/// World from model, a translation: the floor under the lowest vertex (`verts` in the
/// camera frame, `r_cm` the camera-from-model rotation), the pelvis over the walked path.
fn world_offset(verts: &[Vec3], r_cm: Mat3, model_from_cam: &Affine3A, pelvis_model: Vec3, path_xz_m: [f32; 2]) -> Vec3 {
    let up_cam = r_cm * Vec3::Y;
    let h_min = verts.iter().fold(f32::INFINITY, |m, v| m.min(up_cam.dot(*v)));
    let floor_model_y = h_min + model_from_cam.translation.y;
    Vec3::new(path_xz_m[0] - pelvis_model.x, -floor_model_y, path_xz_m[1] - pelvis_model.z)
}

/// Contact shadows under the pelvis and the feet (`offset`: world from model).
fn contact_shadows(joints_model: &[Vec3; NUM_JOINTS], offset: Vec3) -> [Blob; 3] {
    let ground = |p: Vec3| Vec2::new(p.x + offset.x, p.z + offset.z);
    let height = |p: Vec3| (p.y + offset.y).max(0.0);
    [
        Blob::new(ground(joints_model[j::PELVIS]), 0.28, 0.3),
        Blob::new(
            ground(joints_model[j::L_FOOT]),
            0.09,
            0.45 * (-height(joints_model[j::L_FOOT]) / 0.12).exp(),
        ),
        Blob::new(
            ground(joints_model[j::R_FOOT]),
            0.09,
            0.45 * (-height(joints_model[j::R_FOOT]) / 0.12).exp(),
        ),
    ]
}

/// The key light's shadow of the body on the floor: capsules along the body's segments
/// (none when the key light is not above), and how many.
fn key_light_shadows(
    rig: &LightRig,
    joints_model: &[Vec3; NUM_JOINTS],
    offset: Vec3,
) -> ([Capsule; SHADOW_SEGMENTS.len()], usize) {
    let mut shadows = [Capsule::default(); SHADOW_SEGMENTS.len()];
    let mut n_shadows = 0;
    if rig.key_from_above() {
        let l = rig.key_dir;
        let on_floor = |p: Vec3| {
            let q = p + offset;
            let k = q.y.max(0.0) / l.y;
            Vec2::new(q.x - l.x * k, q.z - l.z * k)
        };
        for (a, b, r) in SHADOW_SEGMENTS {
            shadows[n_shadows] = Capsule::new(
                on_floor(joints_model[a]),
                on_floor(joints_model[b]),
                r,
                rig.shadow_soft_m,
            );
            n_shadows += 1;
        }
    }
    (shadows, n_shadows)
}
