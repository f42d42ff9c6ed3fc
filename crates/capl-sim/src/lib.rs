//! A simulated wiping world for constraint-aware policy learning (Armesto et al., IJRR 2018):
//! enough physics that the force-based controller of §5 meets the difficulties a real sponge
//! gives it (compliance, friction, misalignment torques, sensor noise), and the paper's
//! demonstration generators (§6.1, §6.2, §7.1, §7.2).
//!
//! | part | item |
//! |---|---|
//! | arm at a fixed step: servo (ideal, velocity lag, position PD), latency, drive limits, joint limits, clamp reports | [`KinematicRobot`], [`RobotParams`], [`Servo`] |
//! | plane, sphere, cylinder, curved panel: signed distance, closest point, analytic normal | [`Surface`], [`Plane`], [`Sphere`], [`Cylinder`], [`CurvedPanel`] |
//! | compliant sponge: normal force, misalignment torques, Coulomb friction | [`Sponge`], [`SpongeParams`], [`Contact`] |
//! | force/torque sensor at `d_S` behind the contact (§7.1), noise, bias, rate | [`FtSensor`], [`SensorParams`] |
//! | all of it stepped together | [`World`] |
//! | §6.1 particle, §6.2 iiwa7, §7.1 LWR4+ human-like, §7.2 stream | [`particle`], [`Iiwa62`], [`HumanDemos71`], [`unsegmented_stream`] |
//! | a fingertip tracker's recording of a person wiping (irregular stamps, glitches) | [`FingertipTracker`] |
//!
//! Conventions: world frame at the robot base; the tool axis `z_T` points from the flange
//! into the surface; surface normals point out of the surface (towards the tool); wrenches are
//! those the environment exerts on the tool. Everything random is drawn from a seeded
//! `Pcg64Mcg`, so a seed gives bit-identical output.

mod contact;
pub mod error;
mod generators;
mod robot;
mod surface;
mod tracker;
mod world;

pub use contact::{Contact, FtSensor, STANDARD_GRAVITY, SensorParams, Sponge, SpongeParams};
pub use error::{Result, SimError};
pub use generators::{HumanDemos71, Iiwa62, LWR_Q0, RadiusDrift, particle, unsegmented_stream};
pub use robot::{ClampCounts, ClampReport, KinematicRobot, RobotParams, Servo};
pub use surface::{CurvedPanel, Cylinder, Plane, Sphere, Surface, SurfacePoint};
pub use tracker::{FingertipTracker, tracker_session};
pub use world::World;
