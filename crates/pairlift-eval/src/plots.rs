//! Report pictures as PNG: coverage curves (the paper's Fig. 9) and MDS scatter plots
//! (Fig. 8). Axes and labels are drawn here on a plotters bitmap; text uses the public-domain
//! 8x8 glyphs of `font8x8`, since plotters' own text needs system font libraries.

use font8x8::UnicodeFonts;
use plotters::prelude::*;
use std::path::Path;

/// Writing a picture failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}")]
pub struct PlotError {
    pub path: String,
    pub what: String,
}

/// One line of a coverage panel.
pub struct Series {
    pub label: String,
    pub colour: (u8, u8, u8),
    /// Dashed instead of solid.
    pub dashed: bool,
    /// (samples, coverage) points, in increasing samples.
    pub points: Vec<(f64, f64)>,
}

/// One panel: a title, what its y axis measures (with unit), and its lines.
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// One group of an MDS scatter plot.
pub struct Group {
    pub label: String,
    pub colour: (u8, u8, u8),
    /// Drawn as crosses (the seed) instead of dots.
    pub cross: bool,
    pub points: Vec<[f64; 2]>,
}

const W: i32 = 440;
const H: i32 = 340;
const LEFT: i32 = 70;
const RIGHT: i32 = 24;
const TOP: i32 = 30;
const BOTTOM: i32 = 44;

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn rgb(c: (u8, u8, u8)) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// Draws `s` with its top-left corner at (x, y), each glyph pixel `scale` pixels wide.
pub(crate) fn text<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    s: &str,
    x: i32,
    y: i32,
    scale: i32,
    c: RGBColor,
) -> Result<(), String> {
    for (i, ch) in s.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS.get(ch).unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    let (px, py) = (x + (i as i32 * 8 + col) * scale, y + row as i32 * scale);
                    for dy in 0..scale {
                        for dx in 0..scale {
                            area.draw_pixel((px + dx, py + dy), &c)
                                .map_err(|e| e.to_string())?;
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// Draws `s` turned a quarter left (reading upwards), its first glyph's bottom-left at (x, y).
fn text_up(area: &Area, s: &str, x: i32, y: i32, c: RGBColor) -> Result<(), String> {
    for (i, ch) in s.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS.get(ch).unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    area.draw_pixel((x + row as i32, y - i as i32 * 8 - col), &c)
                        .map_err(|e| e.to_string())?;
                }
            }
        }
    }
    Ok(())
}

pub(crate) fn text_width(s: &str, scale: i32) -> i32 {
    s.chars().count() as i32 * 8 * scale
}

/// A short label for an axis value: 1k, 10k, 0.152, ...
fn tick_label(v: f64) -> String {
    // A tick at zero computed as lo + k * step can land at -1e-17: print it as 0, not -0.000.
    let v = if v.abs() < 1e-9 { 0.0 } else { v };
    if v >= 1000.0 && (v / 1000.0).fract() == 0.0 {
        format!("{}k", v / 1000.0)
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// Evenly spaced "nice" ticks covering [lo, hi].
fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 * span {
        out.push(t);
        t += step;
    }
    out
}

/// The frame of a panel: maps data to pixels, draws the box, ticks and title.
struct Frame {
    x: (f64, f64),
    y: (f64, f64),
    log_x: bool,
}

impl Frame {
    fn px(&self, x: f64, y: f64) -> (i32, i32) {
        let fx = if self.log_x {
            (x.log10() - self.x.0.log10()) / (self.x.1.log10() - self.x.0.log10())
        } else {
            (x - self.x.0) / (self.x.1 - self.x.0)
        };
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        (
            LEFT + (fx * (W - LEFT - RIGHT) as f64) as i32,
            H - BOTTOM - (fy * (H - TOP - BOTTOM) as f64) as i32,
        )
    }

    fn draw(
        &self,
        area: &Area,
        title: &str,
        x_ticks: &[f64],
        y_ticks: &[f64],
    ) -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        let black = RGBColor(40, 40, 40);
        area.draw(&Rectangle::new(
            [(LEFT, TOP), (W - RIGHT, H - BOTTOM)],
            black.stroke_width(1),
        ))
        .map_err(e)?;
        for &t in x_ticks {
            let (px, _) = self.px(t, self.y.0);
            area.draw(&PathElement::new(
                vec![(px, H - BOTTOM), (px, H - BOTTOM + 5)],
                black,
            ))
            .map_err(e)?;
            let l = tick_label(t);
            text(
                area,
                &l,
                px - text_width(&l, 1) / 2,
                H - BOTTOM + 9,
                1,
                black,
            )?;
        }
        for &t in y_ticks {
            let (_, py) = self.px(self.x.0, t);
            area.draw(&PathElement::new(vec![(LEFT - 5, py), (LEFT, py)], black))
                .map_err(e)?;
            let l = tick_label(t);
            text(area, &l, LEFT - 8 - text_width(&l, 1), py - 4, 1, black)?;
        }
        text(area, title, (W - text_width(title, 2)) / 2, 6, 2, black)
    }
}

fn save(
    path: &Path,
    cols: usize,
    draw: impl Fn(&[Area]) -> Result<(), String>,
) -> Result<(), PlotError> {
    let err = |what: String| PlotError {
        path: path.display().to_string(),
        what,
    };
    let tmp = path.with_extension("tmp.png");
    {
        let root =
            BitMapBackend::new(&tmp, ((W as usize * cols) as u32, H as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let panels = root.split_evenly((1, cols));
        draw(&panels).map_err(err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
}

/// Coverage against the number of samples (log axis), one panel a metric, each with its y
/// axis's label and unit and a legend. Lower is better coverage.
pub fn write_coverage(path: &Path, panels: &[Panel], x_label: &str) -> Result<(), PlotError> {
    save(path, panels.len().max(1), |areas| {
        for (area, p) in areas.iter().zip(panels) {
            let pts = p.series.iter().flat_map(|s| s.points.iter());
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (x, y) in pts.filter(|(x, y)| x.is_finite() && *x > 0.0 && y.is_finite()) {
                (x0, x1, y0, y1) = (x0.min(*x), x1.max(*x), y0.min(*y), y1.max(*y));
            }
            if x0 > x1 {
                (x0, x1, y0, y1) = (1.0, 10.0, 0.0, 1.0);
            }
            if x1 <= x0 {
                x1 = x0 * 10.0;
            }
            let pad = ((y1 - y0) * 0.08).max(1e-6);
            let frame = Frame {
                x: (x0, x1),
                y: (y0 - pad, y1 + pad),
                log_x: true,
            };
            let mut xt = Vec::new();
            let mut d = 10f64.powf(x0.log10().ceil());
            while d <= x1 * 1.0001 {
                xt.push(d);
                d *= 10.0;
            }
            frame.draw(area, &p.title, &xt, &nice_ticks(frame.y.0, frame.y.1, 5))?;
            let grey = RGBColor(40, 40, 40);
            text(
                area,
                x_label,
                (W - text_width(x_label, 1)) / 2,
                H - 18,
                1,
                grey,
            )?;
            let y_mid = TOP + (H - TOP - BOTTOM) / 2;
            text_up(
                area,
                &p.y_label,
                4,
                y_mid + text_width(&p.y_label, 1) / 2,
                grey,
            )?;
            for s in &p.series {
                let line: Vec<(i32, i32)> =
                    s.points.iter().map(|(x, y)| frame.px(*x, *y)).collect();
                let style = rgb(s.colour).stroke_width(2);
                if s.dashed {
                    for seg in line.windows(2) {
                        let (a, b) = (seg[0], seg[1]);
                        for k in (0..10).step_by(2) {
                            let at = |t: f64| {
                                (
                                    a.0 + ((b.0 - a.0) as f64 * t) as i32,
                                    a.1 + ((b.1 - a.1) as f64 * t) as i32,
                                )
                            };
                            area.draw(&PathElement::new(
                                vec![at(k as f64 / 10.0), at((k + 1) as f64 / 10.0)],
                                style,
                            ))
                            .map_err(|e| e.to_string())?;
                        }
                    }
                } else {
                    area.draw(&PathElement::new(line.clone(), style))
                        .map_err(|e| e.to_string())?;
                }
                for p in &line {
                    area.draw(&Circle::new(*p, 3, rgb(s.colour).filled()))
                        .map_err(|e| e.to_string())?;
                }
            }
        }
        for (area, p) in areas.iter().zip(panels) {
            for (i, s) in p.series.iter().enumerate() {
                let y = TOP + 8 + 13 * i as i32;
                let c = rgb(s.colour);
                area.draw(&PathElement::new(
                    vec![(W - RIGHT - 150, y + 4), (W - RIGHT - 132, y + 4)],
                    c.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
                text(area, &s.label, W - RIGHT - 126, y, 1, c)?;
            }
        }
        Ok(())
    })
}

/// Scatter plots sharing one embedding: one panel per (title, groups), the same axes in all.
pub fn write_scatter(path: &Path, panels: &[(String, Vec<Group>)]) -> Result<(), PlotError> {
    let all = panels
        .iter()
        .flat_map(|(_, g)| g.iter().flat_map(|g| g.points.iter()));
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in all.filter(|p| p[0].is_finite() && p[1].is_finite()) {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if lo[0] > hi[0] {
        (lo, hi) = ([0.0; 2], [1.0; 2]);
    }
    let pad = |k: usize| ((hi[k] - lo[k]) * 0.05).max(1e-9);
    let frame = Frame {
        x: (lo[0] - pad(0), hi[0] + pad(0)),
        y: (lo[1] - pad(1), hi[1] + pad(1)),
        log_x: false,
    };
    save(path, panels.len().max(1), |areas| {
        for (area, (title, groups)) in areas.iter().zip(panels) {
            frame.draw(
                area,
                title,
                &nice_ticks(frame.x.0, frame.x.1, 4),
                &nice_ticks(frame.y.0, frame.y.1, 4),
            )?;
            for g in groups {
                let c = rgb(g.colour);
                for p in &g.points {
                    let (x, y) = frame.px(p[0], p[1]);
                    if g.cross {
                        for (a, b) in [((-6, -6), (6, 6)), ((-6, 6), (6, -6))] {
                            area.draw(&PathElement::new(
                                vec![(x + a.0, y + a.1), (x + b.0, y + b.1)],
                                c.stroke_width(3),
                            ))
                            .map_err(|e| e.to_string())?;
                        }
                    } else {
                        area.draw(&Circle::new((x, y), 2, c.filled()))
                            .map_err(|e| e.to_string())?;
                    }
                }
            }
            let mut x = LEFT;
            for g in groups {
                text(area, &g.label, x, H - 18, 1, rgb(g.colour))?;
                x += text_width(&g.label, 1) + 16;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("pairlift-plot-{}-{name}.png", std::process::id()))
    }

    /// Whether the PNG has a pixel of exactly this colour.
    fn has_colour(path: &Path, c: (u8, u8, u8)) -> bool {
        let img = image::open(path).unwrap().to_rgb8();
        img.pixels().any(|p| p.0 == [c.0, c.1, c.2])
    }

    #[test]
    fn coverage_and_scatter_pictures_are_pngs_with_content() {
        let panels = vec![Panel {
            title: "D_I3".into(),
            y_label: "coverage (unitless), lower is better".into(),
            series: vec![
                Series {
                    label: "interaction".into(),
                    colour: (220, 30, 30),
                    dashed: false,
                    points: vec![(1e3, 0.5), (1e4, 0.4), (1e5, 0.35)],
                },
                Series {
                    label: "prior".into(),
                    colour: (0, 0, 0),
                    dashed: true,
                    points: vec![(1e3, 0.6), (1e4, 0.55), (1e5, 0.5)],
                },
            ],
        }];
        let p = tmp("cov");
        write_coverage(&p, &panels, "samples").unwrap();
        // The y axis's label, read upwards in the left margin.
        let img = image::open(&p).unwrap().to_rgb8();
        let label = (0..img.height())
            .filter(|y| (4..12).any(|x| img.get_pixel(x, *y).0 == [40, 40, 40]))
            .count();
        assert!(label > 150, "y label drawn over {label} rows");
        assert!(has_colour(&p, (220, 30, 30)));
        assert!(has_colour(&p, (40, 40, 40)), "axes and labels");
        let empty = tmp("cov-empty");
        write_coverage(
            &empty,
            &[Panel {
                title: "D_I3".into(),
                y_label: "coverage (unitless), lower is better".into(),
                series: vec![],
            }],
            "samples",
        )
        .unwrap();
        assert!(!has_colour(&empty, (220, 30, 30)));
        let s = tmp("mds");
        let groups = vec![
            Group {
                label: "gt".into(),
                colour: (30, 90, 200),
                cross: false,
                points: (0..50).map(|k| [k as f64, (k * k) as f64]).collect(),
            },
            Group {
                label: "seed".into(),
                colour: (0, 0, 0),
                cross: true,
                points: vec![[3.0, 4.0]],
            },
        ];
        write_scatter(&s, &[("1k".into(), groups)]).unwrap();
        assert!(has_colour(&s, (30, 90, 200)));
        assert!(has_colour(&s, (0, 0, 0)), "the seed's cross");
    }

    #[test]
    fn ticks_are_nice_and_cover_the_range() {
        assert_eq!(
            nice_ticks(0.0, 1.0, 5),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(tick_label(10000.0), "10k");
        assert_eq!(tick_label(0.1523), "0.152");
        assert_eq!(tick_label(-1e-17), "0.000");
    }
}
