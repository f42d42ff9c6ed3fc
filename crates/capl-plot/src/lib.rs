//! Figures of capl's results as PNG and SVG: charts, panels, grids and heatmaps, drawn with
//! plotters and a bundled font (DejaVu Sans, `assets/`), so no system fonts are needed. The
//! CLI and xtask draw with it; the library and the Python package do not depend on it.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use capl::{PipelineError, Result};

static FONT: Once = Once::new();

fn ensure_font() {
    FONT.call_once(|| {
        // The bundled font is valid; a failure here would only lose the text of the figures.
        let _ = register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        );
    });
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A line through the points.
    Line,
    /// A dot per point.
    Dots,
    /// A dashed-looking thin line (drawn as small dots at every point).
    Thin,
}

/// One series of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Style.
    pub style: Style,
}

impl Series {
    /// A line series.
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::Line,
        }
    }

    /// A dot series.
    pub fn dots(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::Dots,
        }
    }
}

/// A 2-D chart with labelled axes and a legend.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Caption.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Equal scales on both axes (for paths in a plane).
    pub equal_axes: bool,
}

impl Chart {
    /// An empty chart.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            equal_axes: false,
        }
    }

    /// Adds a series.
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    /// Equal axis scales.
    pub fn equal(mut self) -> Self {
        self.equal_axes = true;
        self
    }

    /// The axis ranges: the data padded by 5 %; with [`equal_axes`](Self::equal_axes), widened
    /// so that a metre is as many pixels along x as along y in a plotting area of
    /// `pixels = (width, height)`.
    fn ranges(&self, pixels: (f64, f64)) -> ((f64, f64), (f64, f64)) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in &self.series {
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    x0 = x0.min(x);
                    x1 = x1.max(x);
                    y0 = y0.min(y);
                    y1 = y1.max(y);
                }
            }
        }
        if !x0.is_finite() {
            return ((0.0, 1.0), (0.0, 1.0));
        }
        let pad = |a: f64, b: f64| {
            let d = (b - a).abs().max(1e-12 * a.abs().max(1.0)).max(1e-9);
            (a - 0.05 * d, b + 0.05 * d)
        };
        let (mut xr, mut yr) = (pad(x0, x1), pad(y0, y1));
        if self.equal_axes {
            let (pw, ph) = (pixels.0.max(1.0), pixels.1.max(1.0));
            let per_pixel = ((xr.1 - xr.0) / pw).max((yr.1 - yr.0) / ph);
            let (cx, cy) = ((xr.0 + xr.1) / 2.0, (yr.0 + yr.1) / 2.0);
            let (hx, hy) = (per_pixel * pw / 2.0, per_pixel * ph / 2.0);
            xr = (cx - hx, cx + hx);
            yr = (cy - hy, cy + hy);
        }
        (xr, yr)
    }
}

/// Margin around a chart's plotting area, and its label areas (pixels).
const MARGIN: u32 = 12;
const X_LABEL_AREA: u32 = 42;
const Y_LABEL_AREA: u32 = 70;
/// Title font sizes tried, largest first, and the line spacing.
const TITLE_SIZES: [u32; 5] = [20, 18, 16, 14, 12];
const TITLE_GAP: u32 = 4;
const LEGEND_FONT: u32 = 13;

/// `title` in lines that fit `width` pixels: the largest font that fits on one line, else on
/// two, else the smallest font on as many lines as needed (words longer than a line stay whole).
fn fit_title<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    width: u32,
) -> (Vec<String>, u32) {
    let wide = |text: &str, size: u32| {
        root.estimate_text_size(text, &TextStyle::from(("sans-serif", size).into_font()))
            .map_or(text.len() as u32 * size * 6 / 10, |(w, _)| w)
    };
    let wrap = |size: u32| {
        let mut lines: Vec<String> = Vec::new();
        for word in title.split_whitespace() {
            match lines.last_mut() {
                Some(line) if wide(&format!("{line} {word}"), size) <= width => {
                    line.push(' ');
                    line.push_str(word);
                }
                _ => lines.push(word.to_owned()),
            }
        }
        lines
    };
    // One line down to 14 px, then two lines down to the smallest size.
    for (max_lines, sizes) in [(1, &TITLE_SIZES[..4]), (2, &TITLE_SIZES[..])] {
        for &size in sizes {
            let lines = wrap(size);
            if lines.len() <= max_lines {
                return (lines, size);
            }
        }
    }
    let size = TITLE_SIZES[TITLE_SIZES.len() - 1];
    (wrap(size), size)
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn draw_chart<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    c: &Chart,
) -> std::result::Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (width, _) = root.dim_in_pixel();

    // The title, fitted to the width, above everything else.
    let (lines, size) = fit_title(root, &c.title, width.saturating_sub(2 * MARGIN));
    let title_style = TextStyle::from(("sans-serif", size).into_font()).pos(
        plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Top,
        ),
    );
    for (k, line) in lines.iter().enumerate() {
        let y = (MARGIN / 2 + k as u32 * (size + TITLE_GAP)) as i32;
        root.draw(&Text::new(
            line.as_str(),
            ((width / 2) as i32, y),
            title_style.clone(),
        ))
        .map_err(e)?;
    }
    let title_h = MARGIN / 2 + lines.len() as u32 * (size + TITLE_GAP);
    let (_, body) = root.split_vertically(title_h);

    // The legend in a strip of its own on the right, outside the data.
    let named: Vec<(usize, &Series)> = c
        .series
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.name.is_empty())
        .collect();
    let legend_font = TextStyle::from(("sans-serif", LEGEND_FONT).into_font());
    let legend_w = named
        .iter()
        .map(|(_, s)| {
            body.estimate_text_size(&s.name, &legend_font)
                .map_or(s.name.len() as u32 * 8, |(w, _)| w)
        })
        .max()
        .map_or(0, |w| (w + 44).min(width / 3));
    let (plot, legend) = body.split_horizontally(width.saturating_sub(legend_w));

    let (pw, ph) = plot.dim_in_pixel();
    let pixels = (
        f64::from(pw.saturating_sub(2 * MARGIN + Y_LABEL_AREA)),
        f64::from(ph.saturating_sub(2 * MARGIN + X_LABEL_AREA)),
    );
    let ((x0, x1), (y0, y1)) = c.ranges(pixels);
    let mut chart = ChartBuilder::on(&plot)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    // As many ticks as fit without their labels running into each other.
    chart
        .configure_mesh()
        .x_labels(((pixels.0 / 75.0) as usize).max(2))
        .y_labels(((pixels.1 / 30.0) as usize).max(2))
        .x_desc(c.x_label.as_str())
        .y_desc(c.y_label.as_str())
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    for (i, s) in c.series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        match s.style {
            Style::Line => {
                chart
                    .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                    .map_err(e)?;
            }
            Style::Dots | Style::Thin => {
                let r = if s.style == Style::Dots { 2 } else { 1 };
                chart
                    .draw_series(
                        pts.into_iter()
                            .map(move |p| Circle::new(p, r, color.filled())),
                    )
                    .map_err(e)?;
            }
        }
    }
    for (row, (i, s)) in named.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let y = (MARGIN + 10 + row as u32 * (LEGEND_FONT + 9)) as i32;
        match s.style {
            Style::Line => legend
                .draw(&PathElement::new(
                    vec![(6, y), (24, y)],
                    color.stroke_width(2),
                ))
                .map_err(e)?,
            Style::Dots | Style::Thin => legend
                .draw(&Circle::new((15, y), 3, color.filled()))
                .map_err(e)?,
        }
        legend
            .draw(&Text::new(
                s.name.as_str(),
                (30, y),
                legend_font
                    .clone()
                    .pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Left,
                        plotters::style::text_anchor::VPos::Center,
                    )),
            ))
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `chart` as `<stem>.png` (900 x 600) and `<stem>.svg`.
///
/// # Errors
/// [`PipelineError::Plot`] naming the file.
pub fn write_chart(stem: &Path, chart: &Chart) -> Result<()> {
    write_stacked(stem, std::slice::from_ref(chart), 600)
}

/// The three charts of a closed-loop run (`context` ends each title, e.g. "on the curved
/// panel"): the tool path after the first contact (top view), the normal force against the
/// desired `f_c` over `seconds`, and the angle between the tool axis and the surface normal.
pub fn run_charts(
    log: &capl::pipeline::RunLog,
    f_c: f64,
    seconds: f64,
    context: &str,
) -> [Chart; 3] {
    let contact = !log.approach_s.is_nan();
    let path = log
        .tool
        .iter()
        .zip(&log.t)
        .filter(|(_, t)| !contact || **t > log.approach_s)
        .map(|(p, _)| (p[0], p[1]))
        .collect();
    [
        Chart::new(format!("tool path {context} (top view)"), "x (m)", "y (m)")
            .equal()
            .with(Series::line("tool path", path)),
        Chart::new(format!("normal force {context}"), "t (s)", "force (N)")
            .with(Series::line(
                "contact force",
                log.t
                    .iter()
                    .zip(&log.force)
                    .map(|(t, f)| (*t, *f))
                    .collect(),
            ))
            .with(Series::line(
                "desired f_c",
                vec![(0.0, f_c), (seconds, f_c)],
            )),
        Chart::new(
            format!("misalignment of the tool axis and the surface normal {context}"),
            "t (s)",
            "angle (deg)",
        )
        .with(Series::line(
            "misalignment",
            log.t
                .iter()
                .zip(&log.misalignment_deg)
                .map(|(t, a)| (*t, *a))
                .collect(),
        )),
    ]
}

/// Writes `charts` stacked top to bottom in one figure, `<stem>.png` and `<stem>.svg`
/// (900 x 450 per chart).
///
/// # Errors
/// [`PipelineError::Plot`] naming the file.
pub fn write_panels(stem: &Path, charts: &[Chart]) -> Result<()> {
    write_stacked(stem, charts, 450)
}

/// Writes `charts` as small multiples, `cols` per row (450 x 400 each), `<stem>.png` and
/// `<stem>.svg`.
///
/// # Errors
/// [`PipelineError::Plot`] naming the file.
pub fn write_grid(stem: &Path, charts: &[Chart], cols: usize) -> Result<()> {
    ensure_font();
    let cols = cols.clamp(1, charts.len().max(1));
    let rows = charts.len().div_ceil(cols).max(1);
    let size = (450 * cols as u32, 400 * rows as u32);
    atomic_figure(&stem.with_extension("png"), |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        for (area, chart) in root.split_evenly((rows, cols)).iter().zip(charts) {
            draw_chart(area, chart)?;
        }
        root.present().map_err(|e| e.to_string())
    })?;
    atomic_figure(&stem.with_extension("svg"), |tmp| {
        let root = SVGBackend::new(tmp, size).into_drawing_area();
        for (area, chart) in root.split_evenly((rows, cols)).iter().zip(charts) {
            draw_chart(area, chart)?;
        }
        root.present().map_err(|e| e.to_string())
    })
}

/// Writes the figure `path` atomically ([`capl::io::AtomicFile`]): `draw` renders into the
/// temporary file beside it (same extension, which selects the image format), renamed over
/// `path` only when complete, so a crash or a drawing error leaves any previous figure intact.
fn atomic_figure(
    path: &Path,
    draw: impl FnOnce(&Path) -> std::result::Result<(), String>,
) -> Result<()> {
    let fail = |m: String| PipelineError::Plot {
        path: path.display().to_string(),
        message: m,
    };
    let out = capl::io::AtomicFile::create(path).map_err(|e| fail(e.to_string()))?;
    draw(out.temp_path()).map_err(fail)?;
    out.commit().map_err(|e| fail(e.to_string()))
}

/// `charts` stacked, `height` pixels each, 900 wide, as PNG and SVG.
fn write_stacked(stem: &Path, charts: &[Chart], height: u32) -> Result<()> {
    ensure_font();
    let k = charts.len().max(1);
    let size = (900, height * k as u32);
    atomic_figure(&stem.with_extension("png"), |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        for (area, chart) in root.split_evenly((k, 1)).iter().zip(charts) {
            draw_chart(area, chart)?;
        }
        root.present().map_err(|e| e.to_string())
    })?;
    atomic_figure(&stem.with_extension("svg"), |tmp| {
        let root = SVGBackend::new(tmp, size).into_drawing_area();
        for (area, chart) in root.split_evenly((k, 1)).iter().zip(charts) {
            draw_chart(area, chart)?;
        }
        root.present().map_err(|e| e.to_string())
    })
}

/// A matrix shown as coloured cells (row 0 at the top), with a colour bar of its range.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    /// Caption.
    pub title: String,
    /// x-axis label (columns).
    pub x_label: String,
    /// y-axis label (rows).
    pub y_label: String,
    /// Row-major values.
    pub values: Vec<Vec<f64>>,
    /// Colour by `log10(value)` (values ≤ 0 get the lowest colour).
    pub log10: bool,
}

fn colour(t: f64) -> RGBColor {
    // Dark blue -> teal -> yellow (viridis-like), t in [0, 1].
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    let lerp = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    RGBColor(
        lerp(stops[i].0, stops[i + 1].0),
        lerp(stops[i].1, stops[i + 1].1),
        lerp(stops[i].2, stops[i + 1].2),
    )
}

fn draw_heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    h: &Heatmap,
) -> std::result::Result<(), String> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let rows = h.values.len();
    let cols = h.values.first().map_or(0, Vec::len);
    let tr = |v: f64| {
        if h.log10 {
            if v > 0.0 { v.log10() } else { f64::NAN }
        } else {
            v
        }
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &h.values {
        for &v in r {
            let t = tr(v);
            if t.is_finite() {
                lo = lo.min(t);
                hi = hi.max(t);
            }
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-12);
    let (main, bar) = root.split_horizontally(760);
    let mut chart = ChartBuilder::on(&main)
        .caption(&h.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..cols as f64, rows as f64..0.0)
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(h.x_label.as_str())
        .y_desc(h.y_label.as_str())
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    chart
        .draw_series((0..rows).flat_map(|r| {
            (0..cols).map(move |c| {
                let t = tr(h.values[r][c]);
                let col = if t.is_finite() {
                    colour((t - lo) / span)
                } else {
                    colour(0.0)
                };
                Rectangle::new(
                    [(c as f64, r as f64), (c as f64 + 1.0, r as f64 + 1.0)],
                    col.filled(),
                )
            })
        }))
        .map_err(e)?;
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(54)
        .margin_right(10)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(if h.log10 { "log10" } else { "value" })
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(e)?;
    let steps = 64;
    cb.draw_series((0..steps).map(|i| {
        let a = lo + span * i as f64 / steps as f64;
        let b = lo + span * (i + 1) as f64 / steps as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            colour(i as f64 / (steps - 1) as f64).filled(),
        )
    }))
    .map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// Cells per side above which a heatmap is shown block-averaged (in the colour domain: of
/// `log10` for log maps): a 900-pixel figure cannot show more, and an SVG of a 539 x 539 window
/// matrix would be 25 MB.
pub const MAX_HEATMAP_CELLS: usize = 120;

fn downsample(h: &Heatmap) -> Heatmap {
    let rows = h.values.len();
    let cols = h.values.first().map_or(0, Vec::len);
    let f = rows.max(cols).div_ceil(MAX_HEATMAP_CELLS).max(1);
    if f == 1 {
        return h.clone();
    }
    let tr = |v: f64| if h.log10 { v.log10() } else { v };
    let back = |v: f64| if h.log10 { 10f64.powf(v) } else { v };
    let values = (0..rows.div_ceil(f))
        .map(|bi| {
            (0..cols.div_ceil(f))
                .map(|bj| {
                    let (mut sum, mut n) = (0.0, 0usize);
                    for r in bi * f..((bi + 1) * f).min(rows) {
                        for c in bj * f..((bj + 1) * f).min(cols) {
                            let t = tr(h.values[r][c]);
                            if t.is_finite() {
                                sum += t;
                                n += 1;
                            }
                        }
                    }
                    if n == 0 {
                        f64::NAN
                    } else {
                        back(sum / n as f64)
                    }
                })
                .collect()
        })
        .collect();
    Heatmap {
        title: format!("{} ({f}x{f} blocks averaged)", h.title),
        values,
        ..h.clone()
    }
}

/// Writes `heatmap` as `<stem>.png` (900 x 720) and `<stem>.svg`, block-averaged beyond
/// [`MAX_HEATMAP_CELLS`] cells per side.
///
/// # Errors
/// [`PipelineError::Plot`] naming the file.
pub fn write_heatmap(stem: &Path, heatmap: &Heatmap) -> Result<()> {
    ensure_font();
    let small = downsample(heatmap);
    let heatmap = &small;
    atomic_figure(&stem.with_extension("png"), |tmp| {
        draw_heatmap(
            &BitMapBackend::new(tmp, (900, 720)).into_drawing_area(),
            heatmap,
        )
    })?;
    atomic_figure(&stem.with_extension("svg"), |tmp| {
        draw_heatmap(
            &SVGBackend::new(tmp, (900, 720)).into_drawing_area(),
            heatmap,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("capl-plot-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn leftovers(d: &Path) -> Vec<String> {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains("partial"))
            .collect()
    }

    #[test]
    fn titles_fit_their_panel_and_keep_every_word() {
        ensure_font();
        let mut buf = vec![0u8; 450 * 400 * 3];
        let root = BitMapBackend::with_buffer(&mut buf, (450, 400)).into_drawing_area();
        let words = [
            "misalignment",
            "of",
            "the",
            "tool",
            "axis",
            "and",
            "the",
            "surface",
            "normal",
            "on",
            "curved",
            "panel",
            "at",
            "[0.414,",
            "-0.004,",
            "0.424]",
            "radii",
            "0.35",
            "/",
            "0.60",
        ];
        for n in [1, 4, 9, 20] {
            let title = words[..n].join(" ");
            let (lines, size) = fit_title(&root, &title, 400);
            assert_eq!(lines.join(" "), title, "no word lost");
            assert!(TITLE_SIZES.contains(&size));
            for line in &lines {
                let (w, _) = root
                    .estimate_text_size(line, &TextStyle::from(("sans-serif", size).into_font()))
                    .unwrap();
                assert!(w <= 400, "'{line}' is {w} px at {size} px");
            }
            if n == 1 {
                assert_eq!((lines.len(), size), (1, TITLE_SIZES[0]));
            }
        }
    }

    #[test]
    fn equal_axes_give_both_axes_one_scale_in_any_panel_shape() {
        let circle: Vec<(f64, f64)> = (0..=64)
            .map(|k| {
                let a = std::f64::consts::TAU * f64::from(k) / 64.0;
                (0.45 + 0.04 * a.cos(), -0.01 + 0.04 * a.sin())
            })
            .collect();
        let chart = Chart::new("c", "x", "y")
            .equal()
            .with(Series::line("c", circle));
        for pixels in [(800.0, 380.0), (300.0, 600.0), (500.0, 500.0)] {
            let ((x0, x1), (y0, y1)) = chart.ranges(pixels);
            let (sx, sy) = ((x1 - x0) / pixels.0, (y1 - y0) / pixels.1);
            assert!(
                (sx / sy - 1.0).abs() < 1e-12,
                "{pixels:?}: {sx} vs {sy} m per pixel"
            );
            assert!(
                x0 <= 0.41 && x1 >= 0.49 && y0 <= -0.05 && y1 >= 0.03,
                "the data inside"
            );
        }
        let free = Chart::new("c", "x", "y").with(Series::line("c", vec![(0.0, 0.0), (1.0, 10.0)]));
        let ((x0, x1), (y0, y1)) = free.ranges((800.0, 380.0));
        assert!(
            (y1 - y0) / (x1 - x0) > 9.0,
            "other charts keep their own scales"
        );
    }

    #[test]
    fn figures_are_written_whole_and_leave_no_temporary_files() {
        let d = dir("ok");
        let chart = Chart::new("t", "x", "y").with(Series::line("s", vec![(0.0, 0.0), (1.0, 2.0)]));
        write_chart(&d.join("chart"), &chart).unwrap();
        let heat = Heatmap {
            title: "h".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            values: vec![vec![1.0, 2.0], vec![3.0, 4.0]],
            log10: false,
        };
        write_heatmap(&d.join("heat"), &heat).unwrap();
        for f in ["chart.png", "chart.svg", "heat.png", "heat.svg"] {
            let len = std::fs::metadata(d.join(f)).unwrap().len();
            assert!(len > 100, "{f}: {len} bytes");
        }
        assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        // Rewriting replaces the previous figure.
        write_chart(&d.join("chart"), &chart).unwrap();
        assert!(leftovers(&d).is_empty());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_unwritable_figure_is_an_error_naming_it_and_keeps_the_old_file() {
        let d = dir("err");
        // A directory where the PNG should go: the rename over it fails after drawing.
        std::fs::create_dir_all(d.join("busy.png").join("x")).unwrap();
        let chart = Chart::new("t", "x", "y").with(Series::line("s", vec![(0.0, 0.0), (1.0, 1.0)]));
        let err = write_chart(&d.join("busy"), &chart)
            .unwrap_err()
            .to_string();
        assert!(err.contains("busy.png"), "{err}");
        assert!(
            d.join("busy.png").join("x").is_dir(),
            "the previous entry is intact"
        );
        assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
        let _ = std::fs::remove_dir_all(&d);
    }
}
