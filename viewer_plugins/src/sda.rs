//! Shared reading of an SDA trace for the views: which layer to show, the query of a BEV cell, and the
//! directions of S, S' and the sampling points in `pano`. Pure; draws nothing.

use glam::DVec3;
use humanoidpano::{Equirect, SphericalCoords};
use recording::msgs::{SdaQuery, SdaTrace};

/// Distinct colours for attention heads (head k uses entry k modulo the length).
pub const HEAD_COLOURS: [egui::Color32; 8] = [
    egui::Color32::from_rgb(255, 80, 80),
    egui::Color32::from_rgb(80, 200, 255),
    egui::Color32::from_rgb(255, 220, 60),
    egui::Color32::from_rgb(190, 110, 255),
    egui::Color32::from_rgb(90, 255, 140),
    egui::Color32::from_rgb(255, 150, 40),
    egui::Color32::from_rgb(255, 120, 220),
    egui::Color32::from_rgb(230, 230, 230),
];

pub fn head_colour(head: usize) -> egui::Color32 {
    HEAD_COLOURS[head % HEAD_COLOURS.len()]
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
