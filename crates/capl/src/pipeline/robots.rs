//! The robot models shipped in `datasets/robots/` (compiled in, so no path is needed).

use capl_kinematics::SerialChain;
use capl_policy::RobotInfo;

use crate::error::Result;

/// `datasets/robots/kuka_iiwa7_r800.urdf`.
pub const IIWA7_URDF: &str = include_str!("../../../../datasets/robots/kuka_iiwa7_r800.urdf");
/// `datasets/robots/kuka_lwr4plus.urdf`.
pub const LWR4_URDF: &str = include_str!("../../../../datasets/robots/kuka_lwr4plus.urdf");

/// A shipped robot: its chain from the base to the wiping tool tip, and its description
/// for model files.
#[derive(Debug, Clone)]
pub struct Robot {
    /// Base link to `wiping_tool_tip`.
    pub chain: SerialChain,
    /// Name, URDF file name and hash, links, joints.
    pub info: RobotInfo,
    /// The URDF text (what a viewer draws the robot from).
    pub urdf: String,
}

fn load(urdf: &str, file: &str, base: &str) -> Result<Robot> {
    let chain = SerialChain::from_urdf_str(urdf, base, "wiping_tool_tip")?;
    let info = RobotInfo::from_chain_bytes(&chain, file, urdf.as_bytes());
    Ok(Robot {
        chain,
        info,
        urdf: urdf.to_owned(),
    })
}

/// The KUKA LBR iiwa 7 R800 with the wiping tool (§6.2).
///
/// # Errors
/// Never for the shipped file; kinematic errors otherwise.
pub fn iiwa7() -> Result<Robot> {
    load(IIWA7_URDF, "kuka_iiwa7_r800.urdf", "iiwa_link_0")
}

/// The KUKA LWR 4+ with the wiping tool and force/torque sensor (§7).
///
/// # Errors
/// Never for the shipped file; kinematic errors otherwise.
pub fn lwr4() -> Result<Robot> {
    load(LWR4_URDF, "kuka_lwr4plus.urdf", "lwr_link_0")
}
