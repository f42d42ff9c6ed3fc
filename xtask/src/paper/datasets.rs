//! `cargo xtask gen-datasets`: the shipped datasets and recordings, regenerated.
use std::path::{Path, PathBuf};

use capl::dataset::{Dataset, RecordingTopics, write_ros2_recording};
use capl::pipeline::robots;

use capl::sim::{
    CurvedPanel, FingertipTracker, HumanDemos71, Iiwa62, Plane, particle, tracker_session,
    unsegmented_stream,
};

use super::{Res, err};

/// The small datasets kept in `datasets/` (for the README and the CLI tutorial), written
/// deterministically from fixed seeds under `root`: capl datasets in `demos/`, and in
/// `recordings/` a plain ROS 2 recording as `ros2 bag record -s mcap` would write it.
///
/// # Errors
/// Generation or write errors.
pub(crate) fn gen_datasets(root: &Path) -> Res<Vec<PathBuf>> {
    let demos = root.join("demos");
    let recordings = root.join("recordings");
    for d in [&demos, &recordings] {
        std::fs::create_dir_all(d).map_err(err("creating the datasets directories"))?;
    }
    let mut written = Vec::new();
    let mut put = |name: &str, ds: &Dataset| -> Res<()> {
        let path = demos.join(name);
        super::write_with_scene(&path, ds)?;
        written.push(path);
        Ok(())
    };
    put("particle.mcap", &particle().map_err(err("§6.1 data"))?)?;
    let iiwa = robots::iiwa7().map_err(err("iiwa7"))?;
    let mut ds = Iiwa62::default()
        .generate(&iiwa.chain)
        .map_err(err("§6.2 data"))?;
    ds.metadata.urdf_file = Some(iiwa.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(iiwa.info.urdf_sha256.clone());
    put("iiwa7_wiping.mcap", &ds)?;
    let lwr = robots::lwr4().map_err(err("LWR4+"))?;
    let mut ds = HumanDemos71 {
        count: 3,
        samples: 600,
        ..HumanDemos71::default()
    }
    .generate(&lwr.chain)
    .map_err(err("§7.1 data"))?;
    ds.metadata.urdf_file = Some(lwr.info.urdf_file.clone());
    ds.metadata.urdf_sha256 = Some(lwr.info.urdf_sha256.clone());
    put("lwr4_wiping_3_tables.mcap", &ds)?;

    // Three other tables wiped with the tool turning about its axis by ±30°: the data in
    // which the tilt constraints are identifiable.
    let mut turning = HumanDemos71 {
        seed: 0x7a11,
        count: 3,
        samples: 1000,
        tool_turn: 30f64.to_radians(),
        ..HumanDemos71::default()
    }
    .generate(&lwr.chain)
    .map_err(err("turning data"))?;
    turning.metadata.urdf_file = Some(lwr.info.urdf_file.clone());
    turning.metadata.urdf_sha256 = Some(lwr.info.urdf_sha256.clone());
    put("lwr4_wiping_turning.mcap", &turning)?;

    // A wiping session on three other tables, recorded in one go: what `capl import` and
    // `capl segment` start from in the tutorial.
    let session = HumanDemos71 {
        seed: 0x5e55,
        count: 3,
        samples: 1000,
        ..HumanDemos71::default()
    }
    .generate(&lwr.chain)
    .map_err(err("session data"))?;
    let stream = unsegmented_stream(&session, 1.0, 2.0, 0x5e55).map_err(err("session stream"))?;
    written.push(record(
        &recordings,
        "lwr4_wiping_session",
        &stream.demonstrations[0],
    )?);

    // A person's fingertip wiping a table tilted by about 15°, tracked at 50 Hz with the
    // tracker's glitches: the tutorial's "your own robot or tracker".
    let normal = [0.2, -0.17, 0.965];
    let table = Plane::new([0.1, 0.0, 0.2], normal).map_err(err("tracker table"))?;
    let tracked = FingertipTracker {
        seed: 0x7ac4,
        ..FingertipTracker::new(table, [0.1, 0.0, 0.2], normal)
    }
    .generate()
    .map_err(err("tracker data"))?;
    written.push(record(
        &recordings,
        "tracker_wiping",
        &tracked.demonstrations[0],
    )?);

    // The same person on four tables in one recording (rests and lifts between them): what
    // the tutorial segments with thresholds from the data.
    let session = tracker_session(
        &[
            [0.0, 0.0, 1.0],
            [0.4, 0.1, 1.0],
            [-0.2, 0.45, 1.0],
            [0.3, -0.3, 1.0],
        ],
        30.0,
        0x5e57,
    )
    .map_err(err("tracker session"))?;
    written.push(record(
        &recordings,
        "tracker_session",
        &session.demonstrations[0],
    )?);

    // The same person wiping a curved panel (radii 0.35 m and 0.6 m, the normal turning by
    // about 7° along each 4 cm circle): what the tutorial learns a position-dependent
    // constraint from.
    let centre = [0.1, 0.0, 0.2];
    let panel = CurvedPanel::train_front(centre).map_err(err("tracker panel"))?;
    let tracked = FingertipTracker {
        seed: 0x7ac5,
        ..FingertipTracker::new(panel, centre, [0.0, 0.0, 1.0])
    }
    .generate()
    .map_err(err("tracker panel data"))?;
    written.push(record(
        &recordings,
        "tracker_curved",
        &tracked.demonstrations[0],
    )?);
    Ok(written)
}

/// Writes `d` as the ROS 2 recording `recordings/{name}.mcap`, named `name` and stamped as a
/// recorder stamps with the wall clock (from 2026-01-01T00:00:00Z).
fn record(recordings: &Path, name: &str, d: &capl::dataset::Demonstration) -> Res<PathBuf> {
    let epoch = 1_767_225_600_000_000_000u64;
    let recorded = capl::dataset::Demonstration::new(
        name,
        d.joint_names().to_vec(),
        d.stamps_ns().iter().map(|t| t + epoch).collect(),
        d.q().to_vec(),
        d.u().to_vec(),
        capl::dataset::VelocitySource::Measured,
    )
    .map_err(err("recording"))?;
    let path = recordings.join(format!("{name}.mcap"));
    write_ros2_recording(&path, &recorded, &RecordingTopics::default())
        .map_err(err("writing the recording"))?;
    Ok(path)
}
