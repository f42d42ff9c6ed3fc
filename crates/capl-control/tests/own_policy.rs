//! A user's own policy behind `ControlPolicy` runs in the controller exactly as the model
//! file's policy it is equivalent to, in closed loop on a tilted plane; a policy that reports
//! secondary tasks of the wrong size faults instead of panicking.

use capl_control::{ControlPolicy, Controller, ControllerConfig, JointSpace, Mode, PrimaryTask};
use capl_kinematics::SerialChain;
use capl_policy::{LinearFeatures, LinearPolicy, LoadedPolicy, PolicyError};
use capl_sim::{
    FtSensor, KinematicRobot, LWR_Q0, Plane, SensorParams, Sponge, SpongeParams, World,
};

fn lwr() -> SerialChain {
    let path = format!(
        "{}/../../datasets/robots/kuka_lwr4plus.urdf",
        env!("CARGO_MANIFEST_DIR")
    );
    SerialChain::from_urdf_file(path, "lwr_link_0", "wiping_tool_tip").unwrap()
}

/// π(q) = k (q_ref - q) + v: a posture pull with a drift, written by hand.
struct Posture {
    k: f64,
    drift: [f64; 7],
}

impl ControlPolicy for Posture {
    fn state_dim(&self) -> usize {
        7
    }
    fn action_dim(&self) -> usize {
        7
    }
    fn pi(&mut self, q: &[f64], out: &mut [f64]) -> Result<(), PolicyError> {
        for i in 0..7 {
            out[i] = self.k * (LWR_Q0[i] - q[i]) + self.drift[i];
        }
        Ok(())
    }
}

/// The same policy as linear features `[q; 1]`.
fn as_linear(k: f64, drift: [f64; 7]) -> LinearPolicy<LinearFeatures> {
    let mut w = vec![0.0; 7 * 8];
    for i in 0..7 {
        w[i * 8 + i] = -k;
        w[i * 8 + 7] = k * LWR_Q0[i] + drift[i];
    }
    LinearPolicy::from_parameters(LinearFeatures::new(7, 7, true), w).unwrap()
}

fn world(chain: &SerialChain, tilt: f64, seed: u64) -> World {
    let robot = KinematicRobot::new(chain.clone(), &LWR_Q0).unwrap();
    let tool = robot.data().tool_position();
    let normal = [tilt.sin(), 0.0, tilt.cos()];
    let point = [tool.x, tool.y, tool.z - 0.02];
    World::new(
        robot,
        Box::new(Plane::new(point, normal).unwrap()),
        Sponge::new(SpongeParams::default()).unwrap(),
        FtSensor::new(SensorParams::default(), seed).unwrap(),
    )
}

#[test]
fn an_own_policy_runs_as_the_equivalent_model_policy() {
    let chain = lwr();
    for (k, (tilt, seed)) in [(0.0, 1u64), (0.2, 2), (-0.15, 3)].into_iter().enumerate() {
        let drift = [0.05 * (k as f64 + 1.0), -0.03, 0.02, 0.0, 0.04, -0.02, 0.01];
        let mut own = Controller::with_policy(
            chain.clone(),
            Posture { k: 0.4, drift },
            PrimaryTask::Force,
            ControllerConfig::default(),
        )
        .unwrap();
        let mut model = Controller::new(
            chain.clone(),
            LoadedPolicy::Linear(as_linear(0.4, drift)),
            PrimaryTask::Force,
            ControllerConfig::default(),
        )
        .unwrap();
        let mut wrapped = Controller::with_policy(
            chain.clone(),
            JointSpace::new(as_linear(0.4, drift)),
            PrimaryTask::Force,
            ControllerConfig::default(),
        )
        .unwrap();
        let mut w = world(&chain, tilt, seed);
        let mut wiped = 0;
        for _ in 0..3000 {
            let q = w.robot().q().to_vec();
            let reading = *w.reading();
            let u = own.step(&q, &reading, 1e-3).unwrap().clone();
            let v = model.step(&q, &reading, 1e-3).unwrap();
            for (a, b) in u.u.iter().zip(&v.u) {
                assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
            }
            assert_eq!(u.mode, v.mode);
            assert_eq!(wrapped.step(&q, &reading, 1e-3).unwrap().u, v.u);
            wiped += usize::from(u.mode == Mode::Wipe);
            w.step(&u.u, 1e-3).unwrap();
        }
        assert!(wiped > 1500, "tilt {tilt}: only {wiped} steps in contact");
    }
}

/// Claims two secondary tasks but reports none.
struct Broken;

impl ControlPolicy for Broken {
    fn state_dim(&self) -> usize {
        7
    }
    fn action_dim(&self) -> usize {
        7
    }
    fn secondary_dim(&self) -> usize {
        2
    }
    fn pi(&mut self, _: &[f64], out: &mut [f64]) -> Result<(), PolicyError> {
        out.fill(0.0);
        Ok(())
    }
}

#[test]
fn a_policy_of_the_wrong_size_is_refused_or_faults() {
    let chain = lwr();
    let mut ctl = Controller::with_policy(
        chain.clone(),
        Broken,
        PrimaryTask::Force,
        ControllerConfig::default(),
    )
    .unwrap();
    let mut w = world(&chain, 0.0, 1);
    let mut faulted = false;
    for _ in 0..2000 {
        let q = w.robot().q().to_vec();
        let cmd = ctl.step(&q, w.reading(), 1e-3).unwrap();
        if cmd.mode == Mode::Fault {
            assert!(cmd.u.iter().all(|u| *u == 0.0));
            faulted = true;
            break;
        }
        let u = cmd.u.clone();
        w.step(&u, 1e-3).unwrap();
    }
    assert!(
        faulted,
        "wrong-sized secondary tasks must fault once wiping starts"
    );
    let wrong = Controller::with_policy(
        chain,
        JointSpace::new(
            LinearPolicy::from_parameters(LinearFeatures::new(6, 6, true), vec![0.0; 42]).unwrap(),
        ),
        PrimaryTask::Force,
        ControllerConfig::default(),
    );
    assert!(wrong.is_err());
}
