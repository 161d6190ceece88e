//! Report pictures as PNG: coverage curves (the paper's Fig. 9) and MDS scatter plots
//! (Fig. 8), drawn with plotters' charts: its axes, ticks, labels and legends. Text is set in
//! DejaVu Sans, embedded in the library (`fonts/`, with its licence) and rendered in pure Rust by
//! plotters' `ab_glyph` feature, so no system font library is needed.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Writing a picture failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {what}")]
pub struct PlotError {
    /// The picture's file.
    pub path: String,
    /// What went wrong.
    pub what: String,
}

/// One line of a coverage panel.
pub struct Series {
    /// The legend's text.
    pub label: String,
    /// Line colour, RGB.
    pub colour: (u8, u8, u8),
    /// Dashed instead of solid.
    pub dashed: bool,
    /// (samples, coverage) points, in increasing samples.
    pub points: Vec<(f64, f64)>,
}

/// One panel: a title, what its y axis measures (with unit), and its lines.
pub struct Panel {
    /// Drawn above the panel.
    pub title: String,
    /// The y axis's label, with unit.
    pub y_label: String,
    /// Its lines.
    pub series: Vec<Series>,
}

/// One group of an MDS scatter plot.
pub struct Group {
    /// The legend's text.
    pub label: String,
    /// Marker colour, RGB.
    pub colour: (u8, u8, u8),
    /// Drawn as crosses (the seed) instead of dots.
    pub cross: bool,
    /// The embedded points.
    pub points: Vec<[f64; 2]>,
}

const W: i32 = 440;
const H: i32 = 340;
/// The margins of a panel's plotting area: the y axis's label and ticks on the left, the x
/// axis's on the bottom.
const LEFT: u32 = 70;
const RIGHT: u32 = 24;
const BOTTOM: u32 = 44;

/// The colour of axes and text.
pub(crate) const INK: RGBColor = RGBColor(40, 40, 40);

/// The family name the embedded font is registered under with plotters.
pub(crate) const FONT: &str = "sans-serif";
const DEJAVU_SANS: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// Registers the embedded font with plotters (once a process); text drawn before this fails.
pub(crate) fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, DEJAVU_SANS).is_ok()
    });
    if *ok {
        Ok(())
    } else {
        Err("the embedded font fonts/DejaVuSans.ttf is not a font plotters reads".into())
    }
}

/// Text of `size` pixels in the embedded font.
pub(crate) fn font(size: u32, c: RGBColor) -> TextStyle<'static> {
    (FONT, size).into_font().color(&c)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

fn rgb(c: (u8, u8, u8)) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// A short label for an axis value: 1k, 10k, 0.152, ...
fn tick_label(v: f64) -> String {
    // A tick at zero computed as lo + k * step can land at -1e-17: print it as 0, not -0.000.
    let v = if v.abs() < 1e-9 { 0.0 } else { v };
    if v >= 1000.0 && (v / 1000.0).fract() == 0.0 {
        format!("{}k", v / 1000.0)
    } else if v.abs() >= 100.0 || (v.abs() >= 1.0 && v.fract().abs() < 1e-9) {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// The label of a tick at log10 value `e` of a log axis: decades only (100, 1k, 10k), the ticks
/// between unlabelled.
fn decade_label(e: f64) -> String {
    if (e - e.round()).abs() < 1e-9 {
        tick_label(10f64.powf(e.round()))
    } else {
        String::new()
    }
}

/// A panel's chart: its title above, room for the axes' ticks and labels left and below.
fn chart_builder<'a, 'b>(
    area: &'a Area<'b>,
    title: &str,
) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.caption(title, font(20, INK))
        .margin_top(4)
        .margin_right(RIGHT)
        .x_label_area_size(BOTTOM)
        .y_label_area_size(LEFT);
    b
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
    register_font().map_err(err)?;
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
    write_lines(path, panels, x_label, true)
}

/// Line charts side by side, one a panel, each with its y axis's label and a legend; x on a
/// log axis (decades labelled) where `log_x`, else linear. Points are marked where a line has
/// few of them (50 or fewer).
pub fn write_lines(
    path: &Path,
    panels: &[Panel],
    x_label: &str,
    log_x: bool,
) -> Result<(), PlotError> {
    // A log axis is drawn as a linear one over log10 x, its ticks labelled at the decades.
    let tx = |x: f64| if log_x { x.log10() } else { x };
    save(path, panels.len().max(1), |areas| {
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        for (area, p) in areas.iter().zip(panels) {
            let pts = p.series.iter().flat_map(|s| s.points.iter());
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for (x, y) in
                pts.filter(|(x, y)| x.is_finite() && (!log_x || *x > 0.0) && y.is_finite())
            {
                let x = tx(*x);
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(*y), y1.max(*y));
            }
            if x0 > x1 {
                (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
            }
            if x1 <= x0 {
                x1 = x0 + 1.0;
            }
            let pad = ((y1 - y0) * 0.08).max(1e-6);
            let mut chart = chart_builder(area, &p.title)
                .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
                .map_err(e)?;
            let x_fmt = |v: &f64| {
                if log_x {
                    decade_label(*v)
                } else {
                    tick_label(*v)
                }
            };
            chart
                .configure_mesh()
                .disable_mesh()
                .axis_style(INK)
                .label_style(font(13, INK))
                .axis_desc_style(font(13, INK))
                .x_labels(if log_x {
                    2 * (x1 - x0).ceil() as usize + 1
                } else {
                    8
                })
                .y_labels(6)
                .x_label_formatter(&x_fmt)
                .y_label_formatter(&|v| tick_label(*v))
                .x_desc(x_label)
                .y_desc(&p.y_label)
                .draw()
                .map_err(e)?;
            for s in &p.series {
                let c = rgb(s.colour);
                let style = c.stroke_width(2);
                let line: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .filter(|(x, _)| !log_x || *x > 0.0)
                    .map(|(x, y)| (tx(*x), *y))
                    .collect();
                let drawn = if s.dashed {
                    chart
                        .draw_series(std::iter::once(DashedPathElement::new(
                            line.clone(),
                            6,
                            4,
                            style,
                        )))
                        .map_err(e)?
                        .legend(move |(x, y)| {
                            DashedPathElement::new([(x, y), (x + 20, y)], 6, 4, style)
                        })
                } else {
                    chart
                        .draw_series(std::iter::once(PathElement::new(line.clone(), style)))
                        .map_err(e)?
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style))
                };
                drawn.label(&s.label);
                if line.len() <= 50 {
                    chart
                        .draw_series(line.iter().map(|p| Circle::new(*p, 3, c.filled())))
                        .map_err(e)?;
                }
            }
            if !p.series.is_empty() {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .legend_area_size(26)
                    .background_style(WHITE.mix(0.75))
                    .border_style(RGBColor(200, 200, 200))
                    .label_font(font(12, INK))
                    .draw()
                    .map_err(e)?;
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
    let (x, y) = (
        (lo[0] - pad(0))..(hi[0] + pad(0)),
        (lo[1] - pad(1))..(hi[1] + pad(1)),
    );
    save(path, panels.len().max(1), |areas| {
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        for (area, (title, groups)) in areas.iter().zip(panels) {
            let mut chart = chart_builder(area, title)
                .build_cartesian_2d(x.clone(), y.clone())
                .map_err(e)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .axis_style(INK)
                .label_style(font(13, INK))
                .x_labels(5)
                .y_labels(5)
                .x_label_formatter(&|v| tick_label(*v))
                .y_label_formatter(&|v| tick_label(*v))
                .draw()
                .map_err(e)?;
            for g in groups {
                let c = rgb(g.colour);
                let at = g.points.iter().map(|p| (p[0], p[1]));
                if g.cross {
                    chart
                        .draw_series(at.map(|p| Cross::new(p, 6, c.stroke_width(3))))
                        .map_err(e)?;
                } else {
                    chart
                        .draw_series(at.map(|p| Circle::new(p, 2, c.filled())))
                        .map_err(e)?;
                }
            }
            // The legend: each group's name in its colour, in a row under the x axis.
            let mut x = LEFT as i32;
            for g in groups {
                let style = font(13, rgb(g.colour));
                area.draw(&Text::new(g.label.as_str(), (x, H - 18), style.clone()))
                    .map_err(e)?;
                let (w, _) = area.estimate_text_size(&g.label, &style).map_err(e)?;
                x += w as i32 + 16;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("pairlift-plot-{}-{name}.png", std::process::id()))
    }

    /// Whether the PNG has a pixel of exactly this colour.
    fn has_colour(path: &Path, c: (u8, u8, u8)) -> bool {
        let img = image::open(path).unwrap().to_rgb8();
        img.pixels().any(|p| p.0 == [c.0, c.1, c.2])
    }

    /// Whether a pixel is text's ink: grey, darker than the background (text is anti-aliased,
    /// so only the glyphs' cores are exactly [`INK`]).
    pub(crate) fn inked(p: [u8; 3]) -> bool {
        p[0] == p[1] && p[1] == p[2] && p[0] < 160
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
        // The y axis's label, read upwards in the left margin (anti-aliased: ink over white).
        let img = image::open(&p).unwrap().to_rgb8();
        let rows: Vec<u32> = (0..img.height())
            .filter(|y| (0..16).any(|x| inked(img.get_pixel(x, *y).0)))
            .collect();
        let label = rows.last().unwrap_or(&0) - rows.first().unwrap_or(&0);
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
    fn tick_labels_are_short() {
        assert_eq!(tick_label(10000.0), "10k");
        assert_eq!(tick_label(0.1523), "0.152");
        assert_eq!(tick_label(50.0), "50");
        assert_eq!(tick_label(2.5), "2.50");
        assert_eq!(tick_label(-1e-17), "0.000");
        assert_eq!(decade_label(3.0), "1k");
        assert_eq!(decade_label(2.0), "100");
        assert_eq!(decade_label(200f64.log10()), "");
    }
}
