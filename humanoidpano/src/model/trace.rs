//! Attention traces: for chosen BEV queries, per layer, the cell, P, S, the SGC offset, the reference and every
//! SDA sampling location with its weight (what the viewer draws). Plain data: no wire format (`recording`
//! stores this type, with its message header, as `humanoidpano_msgs/SdaTrace` and owns the CDR codec).

use serde::{Deserialize, Serialize};

use super::ModelOutput;
use super::input::BevQueries;

/// One BEV query traced through spherical deformable attention in one layer (`humanoidpano_msgs/SdaQuery`).
/// The per-sample vectors hold `num_heads * num_points` entries, head-major.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SdaQueryTrace {
    pub layer: u32,
    pub row: u32,
    pub col: u32,
    /// P of Eq. 2: the cell's 3-D reference point in `bev`, metres.
    pub point_bev_m: [f32; 3],
    /// S of Eq. 2: azimuth atan2(y, x).
    pub phi_rad: f32,
    /// S of Eq. 2: polar angle from +z.
    pub theta_rad: f32,
    /// SGC offset added to phi (Eq. 3-4).
    pub dphi_rad: f32,
    /// SGC offset added to theta (Eq. 3-4).
    pub dtheta_rad: f32,
    /// Reference location on the feature map, feature pixels.
    pub ref_u_px: f32,
    pub ref_v_px: f32,
    /// Sampling location per head x point (entry `h * num_points + k`), feature pixels.
    pub sample_u_px: Vec<f32>,
    pub sample_v_px: Vec<f32>,
    /// Attention weight per head x point.
    pub weights: Vec<f32>,
}

/// The trace of one frame. `header` stamps it where it is kept: nothing (`()`) as [`build_trace`] makes
/// it, the message header in a recording (`recording::msgs::SdaTrace`; see [`Self::with_header`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SdaTrace<H = ()> {
    pub header: H,
    /// Model / config name.
    pub model: String,
    pub num_layers: u32,
    pub num_heads: u32,
    pub num_points: u32,
    pub feature_width: u32,
    pub feature_height: u32,
    pub queries: Vec<SdaQueryTrace>,
}

impl<H> SdaTrace<H> {
    /// The same trace, stamped with `header`.
    pub fn with_header<K>(self, header: K) -> SdaTrace<K> {
        let Self {
            header: _,
            model,
            num_layers,
            num_heads,
            num_points,
            feature_width,
            feature_height,
            queries,
        } = self;
        SdaTrace { header, model, num_layers, num_heads, num_points, feature_width, feature_height, queries }
    }
}

/// Which queries to trace.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TraceSelection {
    All,
    /// Observed cells with `row % n == 0 && col % n == 0`.
    Stride(usize),
    /// These flat cell indices (those that are observed).
    Cells(Vec<u32>),
}

impl TraceSelection {
    /// Positions in `queries.cells` of the selected queries.
    pub fn indices(&self, queries: &BevQueries) -> Vec<usize> {
        let cols = queries.grid.cols.max(1);
        match self {
            Self::All => (0..queries.len()).collect(),
            Self::Stride(n) => {
                let n = (*n).max(1);
                (0..queries.len())
                    .filter(|&i| {
                        let c = queries.cells[i] as usize;
                        (c / cols).is_multiple_of(n) && (c % cols).is_multiple_of(n)
                    })
                    .collect()
            }
            Self::Cells(cells) => (0..queries.len()).filter(|&i| cells.contains(&queries.cells[i])).collect(),
        }
    }
}

/// Builds the trace of batch element `batch` for the selected queries (positions into `queries`).
pub fn build_trace(
    output: &ModelOutput,
    model: &str,
    batch: usize,
    queries: &BevQueries,
    selected: &[usize],
) -> candle_core::Result<SdaTrace> {
    let (_, _, fh, fw) = output.features.dims4()?;
    let mut trace = SdaTrace {
        model: model.to_string(),
        num_layers: output.layers.len() as u32,
        feature_width: fw as u32,
        feature_height: fh as u32,
        ..Default::default()
    };
    let cols = queries.grid.cols.max(1);
    for (layer, per_batch) in output.layers.iter().enumerate() {
        let Some(it) = per_batch.get(batch) else {
            candle_core::bail!("trace: batch {batch} not in the output");
        };
        let nq = it.reference.dim(0)?;
        if nq != queries.len() {
            candle_core::bail!("trace: output has {nq} queries, the query set {}", queries.len());
        }
        let (_, heads, points, _) = it.sda.locations.dims4()?;
        trace.num_heads = heads as u32;
        trace.num_points = points as u32;
        let offsets = it.spherical_offsets.to_vec2::<f32>()?;
        let reference = it.reference.to_vec2::<f32>()?;
        let locations = it.sda.locations.flatten_from(1)?.to_vec2::<f32>()?;
        let weights = it.sda.weights.flatten_from(1)?.to_vec2::<f32>()?;
        for &i in selected {
            if i >= nq {
                candle_core::bail!("trace: query {i} of {nq}");
            }
            let cell = queries.cells[i] as usize;
            let loc = &locations[i];
            trace.queries.push(SdaQueryTrace {
                layer: layer as u32,
                row: (cell / cols) as u32,
                col: (cell % cols) as u32,
                point_bev_m: queries.points_bev_m[i],
                phi_rad: queries.spherical[i][0],
                theta_rad: queries.spherical[i][1],
                dphi_rad: offsets[i][0],
                dtheta_rad: offsets[i][1],
                ref_u_px: reference[i][0],
                ref_v_px: reference[i][1],
                sample_u_px: loc.iter().step_by(2).copied().collect(),
                sample_v_px: loc.iter().skip(1).step_by(2).copied().collect(),
                weights: weights[i].clone(),
            });
        }
    }
    Ok(trace)
}
