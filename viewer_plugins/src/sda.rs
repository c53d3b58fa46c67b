//! Shared reading of an SDA trace for the views: which layer to show, the query of a BEV cell, and the
//! directions of S, S' and the sampling points in `pano`. Pure; draws nothing.

use glam::DVec3;
use humanoidpano::{Equirect, SphericalCoords};
use recording::msgs::{SdaQuery, SdaTrace};

/// Head colours are the shared palette's (the Rerun export uses the same).
pub use crate::colormap::head_colour;

/// Why a frame has no SDA drawing: it carries no trace (`hpano view --weights` traces live, `hpano infer`
/// writes them).
pub const NO_TRACE_NOTE: &str = "no SDA trace in this frame (`hpano view FILE --weights W` traces live in a \
                                 recording without predictions; `hpano infer FILE --weights W --out \
                                 OUT.mcap` records them)";

/// Radius of a sample's marker, screen points: its area grows with the attention weight.
pub fn sample_radius(weight: f32) -> f32 {
    2.0 + 10.0 * weight.clamp(0.0, 1.0).sqrt()
}

/// The traced queries of the layer a view shows, read for drawing, or why there are none.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShownQueries {
    pub queries: Vec<QueryGeometry>,
    /// Heads of the trace (0 without one).
    pub num_heads: u32,
    pub note: Option<String>,
}

/// Every query of `trace`'s layer `wanted` (or its last layer) against a panorama of `pano_size`.
pub fn shown_queries(trace: Option<&SdaTrace>, wanted: Option<u32>, pano_size: [u32; 2]) -> ShownQueries {
    let Some(trace) = trace else {
        return ShownQueries { note: Some(NO_TRACE_NOTE.into()), ..Default::default() };
    };
    let mut out = ShownQueries { num_heads: trace.num_heads, ..Default::default() };
    match layer_to_show(trace, wanted) {
        None => out.note = Some("the SDA trace holds no queries".into()),
        Some(layer) => {
            out.queries = trace
                .queries
                .iter()
                .filter(|q| q.layer == layer)
                .map(|q| query_geometry(trace, q, pano_size))
                .collect();
        }
    }
    out
}

/// The layer to show: `wanted` when the trace has it, else the last layer present.
pub fn layer_to_show(trace: &SdaTrace, wanted: Option<u32>) -> Option<u32> {
    let last = trace.queries.iter().map(|q| q.layer).max()?;
    Some(wanted.filter(|w| trace.queries.iter().any(|q| q.layer == *w)).unwrap_or(last))
}

/// The traced query of cell (row, col) in `layer`.
pub fn query_of_cell(trace: &SdaTrace, layer: u32, cell: (u32, u32)) -> Option<&SdaQuery> {
    trace.queries.iter().find(|q| q.layer == layer && (q.row, q.col) == cell)
}

/// One sampling point of a query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub head: usize,
    pub point: usize,
    /// Unit direction in `pano`.
    pub direction: DVec3,
    /// Feature-map location scaled to a panorama of the caller's size, px.
    pub pano_uv: (f32, f32),
    pub weight: f32,
}

/// A query read for drawing: S (Eq. 2), S' = S + SGC offset, and its samples.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryGeometry {
    pub layer: u32,
    pub cell: (u32, u32),
    pub s_direction: DVec3,
    pub s_prime_direction: DVec3,
    pub s_pano_uv: (f32, f32),
    pub s_prime_pano_uv: (f32, f32),
    pub samples: Vec<Sample>,
}

/// Reads `query` of `trace` against a panorama of `pano_size`. Sample vectors shorter than
/// heads x points (a damaged trace) give only the samples present.
pub fn query_geometry(trace: &SdaTrace, query: &SdaQuery, pano_size: [u32; 2]) -> QueryGeometry {
    let pano = Equirect::new(pano_size[0].max(1), pano_size[1].max(1));
    let feature = Equirect::new(trace.feature_width.max(1), trace.feature_height.max(1));
    let sx = pano.width as f32 / feature.width as f32;
    let sy = pano.height as f32 / feature.height as f32;
    let s = SphericalCoords { phi: query.phi_rad as f64, theta: query.theta_rad as f64 };
    let s_prime = SphericalCoords {
        phi: (query.phi_rad + query.dphi_rad) as f64,
        theta: (query.theta_rad + query.dtheta_rad) as f64,
    };
    let to_uv = |c: SphericalCoords| {
        let (u, v) = pano.spherical_to_pixel(c);
        (pano.wrap_u(u) as f32, v as f32)
    };
    let points = trace.num_points.max(1) as usize;
    let samples = query
        .sample_u_px
        .iter()
        .zip(&query.sample_v_px)
        .zip(&query.weights)
        .enumerate()
        .filter(|(_, ((u, v), w))| u.is_finite() && v.is_finite() && w.is_finite())
        .map(|(k, ((&u, &v), &weight))| Sample {
            head: k / points,
            point: k % points,
            direction: feature.pixel_to_direction(u as f64, v as f64),
            pano_uv: (humanoidpano::equirect::wrap_f32(u * sx, pano.width as f32), v * sy),
            weight,
        })
        .collect();
    QueryGeometry {
        layer: query.layer,
        cell: (query.row, query.col),
        s_direction: s.to_direction(),
        s_prime_direction: s_prime.to_direction(),
        s_pano_uv: to_uv(s),
        s_prime_pano_uv: to_uv(s_prime),
        samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace() -> SdaTrace {
        SdaTrace {
            num_layers: 2,
            num_heads: 2,
            num_points: 2,
            feature_width: 64,
            feature_height: 32,
            queries: vec![
                SdaQuery { layer: 0, row: 1, col: 2, ..Default::default() },
                SdaQuery {
                    layer: 1,
                    row: 1,
                    col: 2,
                    phi_rad: 0.0,
                    theta_rad: std::f32::consts::FRAC_PI_2,
                    dphi_rad: 0.1,
                    dtheta_rad: 0.0,
                    sample_u_px: vec![32.0, 16.0, 0.5, f32::NAN],
                    sample_v_px: vec![16.0, 16.0, 8.0, 1.0],
                    weights: vec![0.7, 0.3, 1.0, 0.0],
                    ..Default::default()
                },
            ],
            ..Default::default()
        }
    }

    #[test]
    fn layer_and_cell_lookup() {
        let t = trace();
        assert_eq!(layer_to_show(&t, None), Some(1));
        assert_eq!(layer_to_show(&t, Some(0)), Some(0));
        assert_eq!(layer_to_show(&t, Some(7)), Some(1));
        assert!(query_of_cell(&t, 1, (1, 2)).is_some());
        assert!(query_of_cell(&t, 1, (2, 1)).is_none());
        assert_eq!(layer_to_show(&SdaTrace::default(), None), None);
    }

    #[test]
    fn shown_queries_pick_the_layer_or_explain() {
        let t = trace();
        let shown = shown_queries(Some(&t), None, [640, 320]);
        assert_eq!((shown.queries.len(), shown.num_heads, shown.note), (1, 2, None));
        assert_eq!(shown.queries[0].layer, 1);
        assert_eq!(shown_queries(None, None, [640, 320]).note.as_deref(), Some(NO_TRACE_NOTE));
        assert!(shown_queries(Some(&SdaTrace::default()), None, [640, 320]).note.is_some());
        assert_eq!(sample_radius(1.0), 12.0);
    }

    #[test]
    fn geometry_maps_feature_pixels_to_the_panorama() {
        let t = trace();
        let g = query_geometry(&t, &t.queries[1], [640, 320]);
        // S looks along +x: the panorama's centre.
        assert!((g.s_pano_uv.0 - 320.0).abs() < 1e-3 && (g.s_pano_uv.1 - 160.0).abs() < 1e-3);
        // +phi moves left on the panorama.
        assert!(g.s_prime_pano_uv.0 < 320.0);
        assert_eq!(g.samples.len(), 3, "the NaN sample is dropped");
        assert_eq!((g.samples[0].head, g.samples[0].point), (0, 0));
        assert_eq!((g.samples[2].head, g.samples[2].point), (1, 0));
        assert_eq!(g.samples[0].pano_uv, (320.0, 160.0));
        assert!((g.samples[0].direction - DVec3::X).length() < 1e-9);
    }
}
