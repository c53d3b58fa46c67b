//! `hpano synth`: record a synthetic humanoid walk (panorama, Mid-360, /tf, BEV ground truth) to MCAP.
//! Parses and checks options, shows progress; the world and its recorder live in `synthetic`.

use anyhow::{Context as _, bail};
use glam::DVec3;
use humanoidpano::Isometry3;
use humanoidpano::bev::BevGrid;
use synthetic::{BevSpec, Mid360, Realism, RecordOptions, SynthConfig, World, record};

#[derive(Clone, Debug, clap::Args)]
pub struct SynthArgs {
    /// Output MCAP file.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Fixes the scene, the walk and the sensor mounting.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Length of the recording, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Panorama width in pixels (height is half); even.
    #[arg(long, default_value_t = 1024)]
    pub pano_width: u32,
    /// BEV grid cells per side.
    #[arg(long, default_value_t = 200)]
    pub bev_cells: u32,
    /// BEV cell size, metres.
    #[arg(long, default_value_t = 0.05)]
    pub bev_res: f64,
    /// Record a wrong extrinsic: "yaw,pitch,roll deg; x,y,z m" (the error applied to pano_from_lidar;
    /// the units and the translation part are optional). The truth goes to the `hpano.truth` metadata.
    #[arg(long, allow_hyphen_values = true)]
    pub miscalibrate: Option<String>,
    /// Amplitude of the joint-induced camera drift relative to the LiDAR, degrees (0: off); the true
    /// extrinsic of every frame is then written on /synth/truth/tf.
    #[arg(long, default_value_t = 0.0)]
    pub drift_deg: f64,
    /// LiDAR points per second (the Mid-360 fires 200 000; fewer keep sample files small).
    #[arg(long, default_value_t = 200_000)]
    pub lidar_rate: u32,
    /// JPEG quality of the panorama, 1..=100.
    #[arg(long, default_value_t = 85)]
    pub jpeg_quality: u8,
    /// Turn every realism option on at typical values (35 ms time offset, 1 ms jitter, 25 ms rolling
    /// shutter, reflectivity coupling 0.3, exposure drift, lenses 0.03 m apart); the options below override
    /// them one by one. The true values go to the `hpano.truth` metadata.
    #[arg(long)]
    pub realistic: bool,
    /// Camera stamp minus the true mid-exposure time, ms (USB latency; -100..=500).
    #[arg(long, allow_hyphen_values = true)]
    pub time_offset_ms: Option<f64>,
    /// 1-sigma jitter of each panorama stamp, ms (0..=20).
    #[arg(long)]
    pub time_jitter_ms: Option<f64>,
    /// Rolling-shutter readout, top row to bottom row, ms (0: global shutter; at most the frame period).
    #[arg(long)]
    pub rolling_shutter_ms: Option<f64>,
    /// How much LiDAR reflectivity follows the visible albedo, 0..=1 (1: fully; below 1 glass, mirrors and
    /// black surfaces also lose returns).
    #[arg(long)]
    pub reflectivity_coupling: Option<f64>,
    /// Auto-exposure and white balance that change over the walk (true or false).
    #[arg(long, num_args = 0..=1, default_missing_value = "true")]
    pub exposure_drift: Option<bool>,
    /// Distance between the two lens centres, metres (0..=0.2; 0: one centre of projection); the images are
    /// stitched at 2 m, so nearer objects break at the seams.
    #[arg(long)]
    pub seam_parallax_m: Option<f64>,
}

/// Parses "yaw,pitch,roll deg; x,y,z m" into the error transform (angles in degrees, offsets in metres).
pub fn parse_miscalibration(text: &str) -> anyhow::Result<Isometry3> {
    let parts: Vec<&str> = text.split(';').collect();
    if parts.is_empty() || parts.len() > 2 {
        bail!("--miscalibrate {text:?}: expected \"yaw,pitch,roll deg; x,y,z m\"");
    }
    let triple = |part: &str, unit: &str, what: &str| -> anyhow::Result<[f64; 3]> {
        let trimmed = part.trim();
        let body = trimmed.strip_suffix(unit).unwrap_or(trimmed).trim();
        let values: Vec<&str> = body.split(',').map(str::trim).collect();
        if values.len() != 3 {
            bail!("--miscalibrate {text:?}: {what} needs 3 comma-separated numbers, got {:?}", body);
        }
        let mut out = [0.0; 3];
        for (slot, v) in out.iter_mut().zip(&values) {
            *slot = v
                .parse::<f64>()
                .with_context(|| format!("--miscalibrate {text:?}: {what}: {v:?} is not a number"))?;
            if !slot.is_finite() {
                bail!("--miscalibrate {text:?}: {what}: {v:?} is not finite");
            }
        }
        Ok(out)
    };
    let [yaw, pitch, roll] = triple(parts[0], "deg", "yaw,pitch,roll (degrees)")?;
    if [yaw, pitch, roll].iter().any(|a| a.abs() > 180.0) {
        bail!("--miscalibrate {text:?}: angles must be within +-180 deg");
    }
    let [x, y, z] = match parts.get(1) {
        Some(p) => triple(p, "m", "x,y,z (metres)")?,
        None => [0.0; 3],
    };
    if [x, y, z].iter().any(|v| v.abs() > 10.0) {
        bail!("--miscalibrate {text:?}: offsets must be within +-10 m");
    }
    Ok(Isometry3::from_yaw_pitch_roll(
        yaw.to_radians(),
        pitch.to_radians(),
        roll.to_radians(),
        DVec3::new(x, y, z),
    ))
}

impl SynthArgs {
    /// The rig's imperfections: `--realistic`'s values or the ideal rig, each overridden by its own flag.
    pub fn realism(&self) -> Realism {
        let base = if self.realistic { Realism::REALISTIC } else { Realism::default() };
        Realism {
            time_offset_ms: self.time_offset_ms.unwrap_or(base.time_offset_ms),
            time_jitter_ms: self.time_jitter_ms.unwrap_or(base.time_jitter_ms),
            rolling_shutter_ms: self.rolling_shutter_ms.unwrap_or(base.rolling_shutter_ms),
            reflectivity_coupling: self.reflectivity_coupling.unwrap_or(base.reflectivity_coupling),
            exposure_drift: self.exposure_drift.unwrap_or(base.exposure_drift),
            seam_parallax_m: self.seam_parallax_m.unwrap_or(base.seam_parallax_m),
        }
    }

    /// The command line's defaults (clap's, so they cannot drift from the flags' declarations).
    pub(crate) fn defaults() -> Self {
        use clap::{Args as _, FromArgMatches as _};
        let command = SynthArgs::augment_args(clap::Command::new("synth"));
        let matches = command.get_matches_from(["synth", "--out", "defaults.mcap"]);
        SynthArgs::from_arg_matches(&matches).expect("the defaults parse")
    }
}

/// The world and recording options of `args`; their ranges are checked where they are defined
/// ([`SynthConfig::validate`], [`RecordOptions::validate`]). A refusal names the flag: each flag is tried
/// alone on the defaults, so the first one the validators refuse is the one reported.
fn check(args: &SynthArgs) -> anyhow::Result<(SynthConfig, RecordOptions)> {
    let miscalibration = args.miscalibrate.as_deref().map(parse_miscalibration).transpose()?;
    let world = |a: &SynthArgs| SynthConfig {
        seed: a.seed,
        duration_s: a.seconds,
        drift_deg: a.drift_deg,
        realism: a.realism(),
        lidar: Mid360 { points_per_second: a.lidar_rate, ..Mid360::default() },
        bev: BevSpec {
            grid: BevGrid { rows: a.bev_cells, cols: a.bev_cells, resolution_m: a.bev_res as f32 },
            ..BevSpec::default()
        },
        ..SynthConfig::default()
    };
    let recording = |a: &SynthArgs| RecordOptions {
        pano_width: a.pano_width,
        jpeg_quality: a.jpeg_quality,
        ..RecordOptions::default()
    };
    let (config, options) = (world(args), RecordOptions { miscalibration, ..recording(args) });
    if config.validate().is_ok() && options.validate().is_ok() {
        return Ok((config, options));
    }
    let defaults = SynthArgs::defaults();
    let flags: [(&str, &dyn Fn(&mut SynthArgs)); 13] = [
        ("--seconds", &|a| a.seconds = args.seconds),
        ("--time-offset-ms", &|a| a.time_offset_ms = args.time_offset_ms),
        ("--time-jitter-ms", &|a| a.time_jitter_ms = args.time_jitter_ms),
        ("--rolling-shutter-ms", &|a| a.rolling_shutter_ms = args.rolling_shutter_ms),
        ("--reflectivity-coupling", &|a| a.reflectivity_coupling = args.reflectivity_coupling),
        ("--seam-parallax-m", &|a| a.seam_parallax_m = args.seam_parallax_m),
        ("--realistic", &|a| a.realistic = args.realistic),
        ("--drift-deg", &|a| a.drift_deg = args.drift_deg),
        ("--lidar-rate", &|a| a.lidar_rate = args.lidar_rate),
        ("--bev-cells", &|a| a.bev_cells = args.bev_cells),
        ("--bev-res", &|a| a.bev_res = args.bev_res),
        ("--pano-width", &|a| a.pano_width = args.pano_width),
        ("--jpeg-quality", &|a| a.jpeg_quality = args.jpeg_quality),
    ];
    for (flag, set) in flags {
        let mut alone = defaults.clone();
        set(&mut alone);
        let refused = world(&alone).validate().map_err(anyhow::Error::from).err();
        let refused = refused.or_else(|| recording(&alone).validate().map_err(anyhow::Error::from).err());
        if let Some(err) = refused {
            bail!("{flag}: {err}");
        }
    }
    options.validate().context("--miscalibrate")?;
    config.validate().context("checking the world options")?;
    Ok((config, options))
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let (config, options) = check(&args)?;
    let world = World::new(config).context("building the synthetic world")?;
    let frames = world.frame_count();
    let bar = crate::progress::bar(frames as u64, "synth");
    let path = record(&world, &args.out, &options, &mut |_| bar.inc(1))
        .with_context(|| format!("writing {}", args.out.display()))?;
    bar.finish_and_clear();
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "{}: {frames} frames ({:.1} s, {:?} scene of {} rooms, walk {:.1} m), {:.1} MB",
        path.display(),
        args.seconds,
        world.scene.kind,
        world.scene.rooms.len(),
        world.walk.speed_mps * args.seconds,
        size as f64 / 1e6
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn miscalibration_parses_with_and_without_units() {
        let a = parse_miscalibration("2,-1,0.5 deg; 0.02,0,-0.01 m").unwrap();
        let (y, p, r) = a.yaw_pitch_roll();
        assert!(
            (y.to_degrees() - 2.0).abs() < 1e-9
                && (p.to_degrees() + 1.0).abs() < 1e-9
                && (r.to_degrees() - 0.5).abs() < 1e-9
        );
        assert!((a.translation - DVec3::new(0.02, 0.0, -0.01)).length() < 1e-12);
        let b = parse_miscalibration("1, 2, 3").unwrap();
        assert_eq!(b.translation, DVec3::ZERO);
        for bad in [
            "",
            "1,2",
            "1,2,3,4",
            "a,b,c",
            "1,2,3; 1,2",
            "1,2,3; 1,2,3; 4,5,6",
            "500,0,0",
            "1,2,3; 20,0,0",
            "nan,0,0",
        ] {
            assert!(parse_miscalibration(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn bad_options_are_rejected_with_the_option_name() {
        let base = || SynthArgs {
            out: "x.mcap".into(),
            seed: 0,
            seconds: 1.0,
            pano_width: 256,
            bev_cells: 50,
            bev_res: 0.1,
            miscalibrate: None,
            drift_deg: 0.0,
            lidar_rate: 200_000,
            jpeg_quality: 85,
            realistic: false,
            time_offset_ms: None,
            time_jitter_ms: None,
            rolling_shutter_ms: None,
            reflectivity_coupling: None,
            exposure_drift: None,
            seam_parallax_m: None,
        };
        assert!(check(&base()).is_ok());
        let cases: [(&str, Box<dyn Fn(&mut SynthArgs)>); 11] = [
            ("--time-offset-ms", Box::new(|a| a.time_offset_ms = Some(f64::NAN))),
            ("--rolling-shutter-ms", Box::new(|a| a.rolling_shutter_ms = Some(250.0))),
            ("--reflectivity-coupling", Box::new(|a| a.reflectivity_coupling = Some(-0.5))),
            ("--seam-parallax-m", Box::new(|a| a.seam_parallax_m = Some(3.0))),
            ("--lidar-rate", Box::new(|a| a.lidar_rate = 0)),
            ("--seconds", Box::new(|a| a.seconds = 0.0)),
            ("--seconds", Box::new(|a| a.seconds = -3.0)),
            ("--pano-width", Box::new(|a| a.pano_width = 100_000)),
            ("--pano-width", Box::new(|a| a.pano_width = 257)),
            ("--bev-cells", Box::new(|a| a.bev_cells = 0)),
            ("--miscalibrate", Box::new(|a| a.miscalibrate = Some("1,2".into()))),
        ];
        for (name, edit) in cases {
            let mut args = base();
            edit(&mut args);
            let err = check(&args).unwrap_err().to_string();
            assert!(err.contains(name), "{err}");
        }
    }
}
