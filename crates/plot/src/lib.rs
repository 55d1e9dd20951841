//! # vservo-plot
//!
//! The figures vservo draws (the paper's Figs. 34-45 and the servoing plots ViSP and Corke's
//! toolboxes show), as PNG files: grids of panels, each a set of line or point series in data
//! coordinates. Built on `plotters` with its bitmap backend; text uses DejaVu Sans embedded in
//! the binary (no system fonts needed, so a plot looks the same on every machine). The image is
//! rendered in memory, encoded with `image`, then written atomically.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// Errors of the plot crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Drawing failed inside plotters.
    #[error("drawing {path}: {message}")]
    Draw {
        /// The target file.
        path: String,
        /// What plotters said.
        message: String,
    },
    /// Writing the file failed.
    #[error(transparent)]
    Io(#[from] vservo_io::Error),
    /// Nothing to draw.
    #[error("{0}")]
    Empty(String),
}

/// The plot crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A polyline through the points.
    Line,
    /// A dot at each point.
    Points,
    /// A polyline with a ring at the first point and a cross at the last one (image-plane paths).
    Path,
    /// A bar from 0 to `y` at each `x`, 0.8 wide; the bar series of a panel stand side by side
    /// in that width (grouped bars: per-class AP, Fig. 22).
    Bars,
}

/// A named series of (x, y) points.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text; empty for none.
    pub name: String,
    /// Points in data coordinates.
    pub points: Vec<(f64, f64)>,
    /// Drawing style.
    pub style: Style,
}

impl Series {
    /// A line series.
    #[must_use]
    pub fn line(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::Line,
        }
    }
    /// A point series.
    #[must_use]
    pub fn points(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::Points,
        }
    }
    /// A path series (start and end marked).
    #[must_use]
    pub fn path(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::Path,
        }
    }
    /// A bar series (see [`Style::Bars`]).
    #[must_use]
    pub fn bars(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
            style: Style::Bars,
        }
    }
}

/// One chart of a figure.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
    /// Logarithmic y axis (non-positive values are dropped).
    pub log_y: bool,
    /// Same scale on both axes (projections, image planes).
    pub equal_axes: bool,
    /// Flip the y axis (image coordinates grow downwards).
    pub flip_y: bool,
    /// Names of the x positions 0, 1, 2, … (a categorical axis: classes); empty for a numeric
    /// axis.
    pub categories: Vec<String>,
}

impl Panel {
    /// A panel with a title and axis labels.
    #[must_use]
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }
    /// Adds a series.
    #[must_use]
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }
    /// Sets a logarithmic y axis.
    #[must_use]
    pub fn log_y(mut self) -> Self {
        self.log_y = true;
        self
    }
    /// Sets equal axis scales.
    #[must_use]
    pub fn equal_axes(mut self) -> Self {
        self.equal_axes = true;
        self
    }
    /// Flips the y axis.
    #[must_use]
    pub fn flip_y(mut self) -> Self {
        self.flip_y = true;
        self
    }
    /// Names the x positions 0, 1, 2, … (a categorical axis).
    #[must_use]
    pub fn categories(mut self, names: Vec<String>) -> Self {
        self.categories = names;
        self
    }
}

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();

fn register_font() {
    FONT_ONCE.call_once(|| {
        // The embedded font is known good; a failure would only lose the text, not the plot.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// The colour of series `i` (Tableau 10).
#[must_use]
pub fn palette(i: usize) -> RGBColor {
    const C: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = C[i % C.len()];
    RGBColor(r, g, b)
}

/// Draws `panels` in a grid of `cols` columns under a figure `title`, each panel `panel_size`
/// pixels, and writes the PNG to `path` atomically.
pub fn figure(
    path: &Path,
    title: &str,
    panels: &[Panel],
    cols: usize,
    panel_size: (u32, u32),
) -> Result<()> {
    if panels.is_empty() {
        return Err(Error::Empty(format!(
            "{}: no panel to draw",
            path.display()
        )));
    }
    register_font();
    let cols = cols.clamp(1, panels.len());
    let rows = panels.len().div_ceil(cols);
    let header = if title.is_empty() { 0 } else { 40 };
    let (w, h) = (
        panel_size.0 * cols as u32,
        panel_size.1 * rows as u32 + header,
    );
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: String| Error::Draw {
        path: path.display().to_string(),
        message: e,
    };
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let body = if header > 0 {
            let (top, rest) = root.split_vertically(header);
            top.titled(title, ("sans-serif", 26))
                .map_err(|e| err(e.to_string()))?;
            rest
        } else {
            root.clone()
        };
        for (area, panel) in body.split_evenly((rows, cols)).iter().zip(panels) {
            draw_panel(area, panel).map_err(err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let img =
        image::RgbImage::from_raw(w, h, buf).ok_or_else(|| err("image buffer size".into()))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| err(e.to_string()))?;
    vservo_io::write_atomic(path, &png)?;
    Ok(())
}

fn bounds(panel: &Panel) -> Option<((f64, f64), (f64, f64))> {
    let mut it = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0));
    let first = it.next()?;
    let (mut x0, mut x1, mut y0, mut y1) = (first.0, first.0, first.1, first.1);
    for (x, y) in it {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if panel.series.iter().any(|s| s.style == Style::Bars) || !panel.categories.is_empty() {
        // Bars stand on 0 and fill ±0.4 around their x; categories are the integers.
        (y0, y1) = (y0.min(0.0), y1.max(0.0));
        let n = panel.categories.len() as f64;
        (x0, x1) = ((x0 - 0.5).min(-0.5), (x1 + 0.5).max(n - 0.5));
        return Some(((x0, x1), (y0, y1 + 0.05 * (y1 - y0).max(1e-12))));
    }
    let pad = |a: f64, b: f64| {
        let d = if b > a {
            (b - a) * 0.05
        } else {
            a.abs().max(1e-9) * 0.05 + 1e-12
        };
        (a - d, b + d)
    };
    if panel.log_y {
        return Some((pad(x0, x1), log_range(y0, y1)));
    }
    let (mut xr, mut yr) = (pad(x0, x1), pad(y0, y1));
    if panel.equal_axes {
        let half = ((xr.1 - xr.0).max(yr.1 - yr.0)) / 2.0;
        let (cx, cy) = ((xr.0 + xr.1) / 2.0, (yr.0 + yr.1) / 2.0);
        xr = (cx - half, cx + half);
        yr = (cy - half, cy + half);
    }
    Some((xr, yr))
}

/// The y range of a log axis: the data's range widened by 1.5× each way, and down to the
/// power of ten below it when no power of ten would fall inside. plotters labels a log axis
/// only at powers of ten and the points between them, so a range inside one decade (say
/// 0.013-0.08) would get no tick labels at all.
fn log_range(y0: f64, y1: f64) -> (f64, f64) {
    let (lo, hi) = (y0 / 1.5, y1 * 1.5);
    if lo.log10().ceil() > hi.log10().floor() {
        // Just below the power of ten: plotters finds it as `10^ceil(ln lo / ln 10)`, which
        // rounding can push a decade up when `lo` is the power itself.
        (0.99 * 10f64.powf(lo.log10().floor()), hi)
    } else {
        (lo, hi)
    }
}

fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &Panel,
) -> std::result::Result<(), String> {
    let Some((xr, yr)) = bounds(panel) else {
        area.titled(&format!("{} (no data)", panel.title), ("sans-serif", 18))
            .map_err(|e| e.to_string())?;
        return Ok(());
    };
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(&panel.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            let category = |x: &f64| -> String {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    panel
                        .categories
                        .get(i as usize)
                        .cloned()
                        .unwrap_or_default()
                } else {
                    String::new()
                }
            };
            let mut mesh = chart.configure_mesh();
            if !panel.categories.is_empty() {
                mesh.x_labels(panel.categories.len() + 1)
                    .x_label_formatter(&category)
                    .disable_x_mesh();
            }
            mesh.x_desc(panel.x_label.as_str())
                .y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 13))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(e)?;
            let mut legend = false;
            let n_bars = panel
                .series
                .iter()
                .filter(|s| s.style == Style::Bars)
                .count();
            let mut bar = 0;
            for (i, s) in panel.series.iter().enumerate() {
                let color = palette(i);
                let pts: Vec<(f64, f64)> = s
                    .points
                    .iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite() && (!panel.log_y || *y > 0.0))
                    .collect();
                let anno = match s.style {
                    Style::Line | Style::Path => chart
                        .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                        .map_err(e)?,
                    Style::Points => {
                        // Dense clouds: small translucent dots so the density shows.
                        let (r, alpha) = if pts.len() > 2000 {
                            (1, 0.2)
                        } else if pts.len() < 50 {
                            (4, 1.0)
                        } else {
                            (2, 1.0)
                        };
                        chart
                            .draw_series(
                                pts.iter()
                                    .map(|p| Circle::new(*p, r, color.mix(alpha).filled())),
                            )
                            .map_err(e)?
                    }
                    Style::Bars => {
                        let w = 0.8 / n_bars as f64;
                        let left = -0.4 + w * bar as f64;
                        bar += 1;
                        chart
                            .draw_series(pts.iter().map(|&(x, y)| {
                                Rectangle::new(
                                    [(x + left, 0.0), (x + left + 0.9 * w, y)],
                                    color.filled(),
                                )
                            }))
                            .map_err(e)?
                    }
                };
                if !s.name.is_empty() {
                    legend = true;
                    anno.label(s.name.as_str()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
                    });
                }
                if s.style == Style::Path {
                    if let (Some(a), Some(b)) = (pts.first(), pts.last()) {
                        chart
                            .draw_series([Circle::new(*a, 5, color.stroke_width(2))])
                            .map_err(e)?;
                        chart
                            .draw_series([Cross::new(*b, 6, color.stroke_width(2))])
                            .map_err(e)?;
                    }
                }
            }
            if legend {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK.mix(0.3))
                    .label_font(("sans-serif", 13))
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()
                    .map_err(e)?;
            }
        }};
    }
    match (panel.log_y, panel.flip_y) {
        (true, _) => body!(
            builder
                .build_cartesian_2d(xr.0..xr.1, (yr.0..yr.1).log_scale())
                .map_err(e)?
        ),
        (false, true) => body!(
            builder
                .build_cartesian_2d(xr.0..xr.1, yr.1..yr.0)
                .map_err(e)?
        ),
        (false, false) => body!(
            builder
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
                .map_err(e)?
        ),
    }
    Ok(())
}

/// A 3-D series, drawn in each projection.
#[derive(Debug, Clone)]
pub struct Series3 {
    /// Legend text; empty for none.
    pub name: String,
    /// Points (in `unit`).
    pub points: Vec<[f64; 3]>,
    /// Drawing style.
    pub style: Style,
}

/// The three orthogonal projections (XY, XZ, YZ) of 3-D series, as panels with equal axes.
#[must_use]
pub fn projection_panels(series: &[Series3], unit: &str) -> Vec<Panel> {
    let names = ["x", "y", "z"];
    [(0, 1), (0, 2), (1, 2)]
        .iter()
        .map(|&(a, b)| {
            let title = format!(
                "{}{} projection",
                names[a].to_uppercase(),
                names[b].to_uppercase()
            );
            let mut panel = Panel::new(
                title,
                format!("{} ({unit})", names[a]),
                format!("{} ({unit})", names[b]),
            )
            .equal_axes();
            for s in series {
                let points = s.points.iter().map(|p| (p[a], p[b])).collect();
                panel = panel.with(Series {
                    name: s.name.clone(),
                    points,
                    style: s.style,
                });
            }
            panel
        })
        .collect()
}

/// The three orthogonal projections (XY, XZ, YZ) of a point cloud in one figure.
pub fn projections(path: &Path, title: &str, points: &[[f64; 3]], unit: &str) -> Result<()> {
    let cloud = Series3 {
        name: String::new(),
        points: points.to_vec(),
        style: Style::Points,
    };
    figure(
        path,
        title,
        &projection_panels(&[cloud], unit),
        3,
        (520, 500),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_axis_always_holds_a_power_of_ten() {
        for (y0, y1) in [
            (0.013, 0.08),
            (0.0018, 0.013),
            (2.0, 3.0),
            (1e-7, 1.0),
            (0.2, 0.3),
            (0.00195, 0.00338),
        ] {
            let (lo, hi) = log_range(y0, y1);
            assert!(lo <= y0 && hi >= y1, "{y0} {y1}: {lo} {hi}");
            // As plotters finds its first key point.
            let decade = 10f64.powf((lo.ln() / 10f64.ln()).ceil());
            assert!(decade >= lo && decade <= hi, "{y0} {y1}: {lo} {hi}");
        }
        // Ranges that already hold one are only padded.
        assert_eq!(log_range(0.0018, 0.013), (0.0018 / 1.5, 0.013 * 1.5));
    }

    #[test]
    fn draws_a_png() {
        let dir = std::env::temp_dir().join(format!("vservo-plot-{}", std::process::id()));
        let p = dir.join("a.png");
        let panel = Panel::new("sine", "t (s)", "y")
            .with(Series::line(
                "sin",
                (0..100)
                    .map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin()))
                    .collect(),
            ))
            .with(Series::path(
                "path",
                vec![(0.0, 0.0), (1.0, 0.5), (2.0, -0.2)],
            ));
        let log = Panel::new("log", "k", "‖e‖")
            .with(Series::line(
                "e",
                (1..50)
                    .map(|i| (i as f64, (-0.2 * i as f64).exp()))
                    .collect(),
            ))
            .log_y();
        figure(&p, "Test figure", &[panel, log], 2, (400, 300)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let img = image::load_from_memory(&bytes).unwrap();
        assert_eq!((img.width(), img.height()), (800, 340));
        projections(
            &dir.join("b.png"),
            "cloud",
            &[[0.0, 1.0, 2.0], [1.0, 0.0, 0.5]],
            "m",
        )
        .unwrap();
        let bars = Panel::new("AP", "class", "AP")
            .with(Series::bars("a", vec![(0.0, 0.5), (1.0, 0.9), (2.0, 0.1)]))
            .with(Series::bars("b", vec![(0.0, 0.4), (1.0, 0.8), (2.0, 0.0)]))
            .categories(vec!["x".into(), "y".into(), "z".into()]);
        assert_eq!(
            bounds(&bars),
            Some(((-0.5, 2.5), (0.0, 0.9 + 0.045))),
            "bars stand on 0 over every category"
        );
        figure(&dir.join("c.png"), "bars", &[bars], 1, (400, 300)).unwrap();
        assert!(figure(&p, "", &[], 1, (10, 10)).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
