//! Resolving the robot of a command: a URDF and two links, or the shipped robot a dataset or
//! model file names by its URDF hash.

use std::path::Path;

use capl::dataset::{Dataset, DatasetMetadata, read_dataset, sha256_hex};
use capl::kinematics::SerialChain;
use capl::pipeline::robots;
pub(crate) use capl::pipeline::robots::Robot;
use capl::policy::{LearnedPolicy, RobotInfo};

use crate::args::RobotArgs;
use crate::error::{CliError, Result, ctx};

/// What the data says about its robot.
pub(crate) struct Hint<'a> {
    /// "dataset 'x.mcap'" or "model file 'p.json'".
    pub(crate) what: String,
    pub(crate) urdf_file: Option<&'a str>,
    pub(crate) urdf_sha256: Option<&'a str>,
    /// Links the model file was learnt with.
    pub(crate) links: Option<(&'a str, &'a str)>,
}

/// Loads `urdf` between `base` and `tip`.
pub(crate) fn from_urdf(urdf: &Path, base: &str, tip: &str) -> Result<Robot> {
    let chain = SerialChain::from_urdf_file(urdf, base, tip)
        .map_err(ctx(format!("loading the chain from '{}'", urdf.display())))?;
    let info = RobotInfo::from_chain(&chain, urdf)
        .map_err(ctx(format!("reading '{}'", urdf.display())))?;
    let urdf = capl::kinematics::read_urdf_file(urdf).map_err(ctx("reading the URDF"))?;
    Ok(Robot { chain, info, urdf })
}

const SHIPPED: [(&str, &str, &str); 2] = [
    ("kuka_iiwa7_r800.urdf", robots::IIWA7_URDF, "iiwa_link_0"),
    ("kuka_lwr4plus.urdf", robots::LWR4_URDF, "lwr_link_0"),
];

/// The robot of `args`, or the shipped robot `hint` names.
pub(crate) fn resolve(args: &RobotArgs, hint: &Hint<'_>) -> Result<Robot> {
    if let Some(urdf) = &args.urdf {
        let (base, tip) = match (&args.base, &args.tip, hint.links) {
            (Some(b), Some(t), _) => (b.as_str(), t.as_str()),
            (None, None, Some(links)) => links,
            _ => {
                return Err(CliError::input(
                    "--urdf needs --base LINK and --tip LINK (the chain's first and last links)",
                ));
            }
        };
        return from_urdf(urdf, base, tip);
    }
    if args.base.is_some() || args.tip.is_some() {
        return Err(CliError::input(
            "--base and --tip need --urdf FILE (the robot they are links of)",
        ));
    }
    let shipped = SHIPPED
        .iter()
        .find(|(file, text, _)| match hint.urdf_sha256 {
            Some(sha) => sha256_hex(text.as_bytes()) == sha,
            None => hint.urdf_file == Some(*file),
        });
    let Some((file, text, base)) = shipped else {
        let named = hint.urdf_file.map_or_else(
            || "names no URDF".to_owned(),
            |f| format!("was made with '{f}', which capl does not ship"),
        );
        return Err(CliError::input(format!(
            "{} {named}: pass --urdf FILE --base LINK --tip LINK for its robot",
            hint.what
        )));
    };
    let (base, tip) = hint.links.unwrap_or((base, "wiping_tool_tip"));
    let chain = SerialChain::from_urdf_str(text, base, tip).map_err(ctx(format!(
        "the shipped '{file}' between '{base}' and '{tip}'"
    )))?;
    let info = RobotInfo::from_chain_bytes(&chain, file, text.as_bytes());
    Ok(Robot {
        chain,
        info,
        urdf: (*text).to_owned(),
    })
}

/// Reads a capl dataset, with the error naming the file.
pub(crate) fn read(path: &Path) -> Result<Dataset> {
    read_dataset(path).map_err(ctx("cannot read the dataset"))
}

/// The robot of a dataset.
pub(crate) fn for_dataset(args: &RobotArgs, ds: &Dataset, path: &Path) -> Result<Robot> {
    for_metadata(args, &ds.metadata, path)
}

/// The robot of a dataset from its metadata alone (as [`capl::dataset::read_dataset_header`]
/// gives it, without reading the samples).
pub(crate) fn for_metadata(
    args: &RobotArgs,
    metadata: &DatasetMetadata,
    path: &Path,
) -> Result<Robot> {
    resolve(
        args,
        &Hint {
            what: format!("dataset '{}'", path.display()),
            urdf_file: metadata.urdf_file.as_deref(),
            urdf_sha256: metadata.urdf_sha256.as_deref(),
            links: None,
        },
    )
}

/// The robot a statistics file was made on: its URDF (a shipped one) and links, unless
/// --urdf says otherwise.
pub(crate) fn for_stats(args: &RobotArgs, robot: &RobotInfo, path: &Path) -> Result<Robot> {
    resolve(
        args,
        &Hint {
            what: format!("statistics file '{}'", path.display()),
            urdf_file: Some(&robot.urdf_file),
            urdf_sha256: Some(&robot.urdf_sha256),
            links: Some((&robot.base_link, &robot.tip_link)),
        },
    )
}

/// Loads a model file and its robot (refusing a URDF other than the model's).
pub(crate) fn for_model(args: &RobotArgs, path: &Path) -> Result<(LearnedPolicy, Robot)> {
    let model = LearnedPolicy::load(path).map_err(ctx("cannot load the model file"))?;
    let robot = resolve(
        args,
        &Hint {
            what: format!("model file '{}'", path.display()),
            urdf_file: Some(&model.robot.urdf_file),
            urdf_sha256: Some(&model.robot.urdf_sha256),
            links: Some((&model.robot.base_link, &model.robot.tip_link)),
        },
    )?;
    model
        .check_robot(&robot.chain, Some(&robot.info.urdf_sha256))
        .map_err(ctx(format!(
            "model file '{}' against the robot",
            path.display()
        )))?;
    Ok((model, robot))
}

/// Parses comma-separated numbers.
pub(crate) fn numbers(what: &str, s: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    CliError::input(format!(
                        "{what}: '{t}' is not a finite number (give comma-separated numbers, e.g. 0,0.5,-1)"
                    ))
                })
        })
        .collect()
}
