//! A sheet of samples beside the 2D annotations that support them (the paper's Fig. 11), PNG.

use crate::plots::{INK, font, register_font};
use glam::DVec2;
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::d_i;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{InteractionCoordinates, Likelihood};
use pairlift_core::skeleton::{NJ, NJ2, PosePair, bones};
use pairlift_core::view::View;
use plotters::prelude::*;
use std::path::Path;

/// One row: a sample's projection, then the annotations nearest to it (normalised, y up), each
/// with its d_I to the sample.
pub struct Row {
    /// Which sample this is, e.g. "chain 0, step 667".
    pub label: String,
    /// The sample's normalised projection (SPEC 5) under its best view.
    pub sample: [DVec2; NJ2],
    /// The nearest annotations, normalised, best first.
    pub annotations: Vec<[DVec2; NJ2]>,
    /// d_I from the sample to each annotation.
    pub d_i: Vec<f64>,
}

/// The row of a sample: its projection under the view (of `views`) where an annotation fits it
/// best, then its `n` nearest distinct annotations in d_I over all those views (brute force:
/// for a handful of pictured samples). `None` where the pair has no local frame.
pub fn nearest_row(
    kb: &KnowledgeBase,
    pair: &PosePair,
    views: &[View],
    n: usize,
    label: String,
) -> Option<Row> {
    let frame = LocalFrame::of(pair).ok()?;
    let mut scored: Vec<(f64, usize, usize)> = Vec::new();
    for (vi, v) in views.iter().enumerate() {
        let q = Likelihood::<InteractionCoordinates>::project(pair, &frame, *v);
        for (k, e) in kb.entries().iter().enumerate() {
            scored.push((d_i(&e.ic, &q), k, vi));
        }
    }
    scored.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut best: Vec<(f64, usize, usize)> = Vec::new();
    for s in scored {
        if best.len() == n {
            break;
        }
        if !best.iter().any(|b| b.1 == s.1) {
            best.push(s);
        }
    }
    let first = best.first()?;
    let q = Likelihood::<InteractionCoordinates>::project(pair, &frame, views[first.2]);
    Some(Row {
        label,
        sample: q.pts,
        annotations: best.iter().map(|b| kb.entries()[b.1].ic.pts).collect(),
        d_i: best.iter().map(|b| b.0).collect(),
    })
}

/// Writing the picture failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}")]
pub struct SheetError {
    /// The picture's file.
    pub path: String,
    /// What went wrong.
    pub what: String,
}

const PANEL: u32 = 240;
/// Height of the header strip naming the columns.
const HEADER: u32 = 20;
const PERSON: [RGBColor; 2] = [RGBColor(30, 90, 200), RGBColor(210, 50, 40)];

/// Writes `s` in ink with its top-left corner at (x, y) of `area`.
fn label<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    s: &str,
    x: i32,
    y: i32,
) -> Result<(), String> {
    area.draw(&Text::new(s, (x, y), font(13, INK)))
        .map_err(|e| e.to_string())
}

fn draw_pair<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    pts: &[DVec2; NJ2],
    grey: bool,
) -> Result<(), String> {
    let (w, h) = area.dim_in_pixel();
    let bg = if grey { RGBColor(242, 242, 242) } else { WHITE };
    area.fill(&bg).map_err(|e| e.to_string())?;
    // Fit the pair into the panel with a margin, keeping its aspect.
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in pts {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let span = (hi - lo).max_element().max(1e-9);
    let scale = 0.85 * w.min(h) as f64 / span;
    let mid = (lo + hi) * 0.5;
    let px = |p: DVec2| {
        let q = (p - mid) * scale;
        ((w as f64 / 2.0 + q.x) as i32, (h as f64 / 2.0 - q.y) as i32)
    };
    for (person, colour) in PERSON.iter().enumerate() {
        let o = person * NJ;
        for (a, b) in bones() {
            let line =
                PathElement::new(vec![px(pts[o + a]), px(pts[o + b])], colour.stroke_width(3));
            area.draw(&line).map_err(|e| e.to_string())?;
        }
        for p in &pts[o..o + NJ] {
            area.draw(&Circle::new(px(*p), 3, colour.filled()))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}

/// Draws the rows under a header naming the columns: each sample (white panel, labelled with its
/// chain and step) then its annotations (grey panels, each with its d_I to the sample); person A
/// blue, person B red. Written to a temporary beside `path` and renamed, so no half picture is
/// left.
pub fn write_sheet(path: &Path, rows: &[Row]) -> Result<(), SheetError> {
    let err = |what: String| SheetError {
        path: path.display().to_string(),
        what,
    };
    register_font().map_err(err)?;
    let cols = 1 + rows.iter().map(|r| r.annotations.len()).max().unwrap_or(0) as u32;
    let tmp = path.with_extension("tmp.png");
    {
        let size = (cols * PANEL, HEADER + rows.len().max(1) as u32 * PANEL);
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (header, body) = root.split_vertically(HEADER);
        for c in 0..cols {
            let name = if c == 0 {
                "sample, its best view".to_string()
            } else {
                format!("nearest annotation {c}")
            };
            label(&header, &name, (c * PANEL) as i32 + 8, 6).map_err(err)?;
        }
        let panels = body.split_evenly((rows.len().max(1), cols as usize));
        for (r, row) in rows.iter().enumerate() {
            let c0 = r * cols as usize;
            let area = panels[c0].margin(4, 4, 4, 4);
            draw_pair(&area, &row.sample, false).map_err(err)?;
            label(&area, &row.label, 4, 4).map_err(err)?;
            for (k, a) in row.annotations.iter().enumerate() {
                let area = panels[c0 + 1 + k].margin(4, 4, 4, 4);
                draw_pair(&area, a, true).map_err(err)?;
                if let Some(d) = row.d_i.get(k) {
                    label(&area, &format!("d_I {d:.3}"), 4, 4).map_err(err)?;
                }
            }
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plots::tests::inked;

    #[test]
    fn a_sheet_is_a_png_with_drawn_pixels() {
        let pair: [DVec2; NJ2] =
            std::array::from_fn(|k| DVec2::new((k % 7) as f64, (k / 7) as f64 + (k / NJ) as f64));
        let rows = vec![
            Row {
                label: "chain 0, step 10".into(),
                sample: pair,
                annotations: vec![pair, pair],
                d_i: vec![0.1, 0.2],
            },
            Row {
                label: "chain 1, step 10".into(),
                sample: pair,
                annotations: vec![pair],
                d_i: vec![0.3],
            },
        ];
        let p = std::env::temp_dir().join(format!("pairlift-sheet-{}.png", std::process::id()));
        write_sheet(&p, &rows).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 2000, "something was drawn");
        // The header and the labels are written in ink (anti-aliased).
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.height(), HEADER + 2 * PANEL);
        let ink = |y0: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
                .filter(|&(x, y)| inked(img.get_pixel(x, y).0))
                .count()
        };
        assert!(ink(0, HEADER) > 100, "column headers");
        assert!(ink(HEADER, HEADER + 20) > 100, "row and d_I labels");
    }
}
