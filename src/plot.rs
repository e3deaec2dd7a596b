//! Multi-panel time-series plots (PNG, JPEG or SVG, by the file name)
//! shared by `eval` and the benchmarks.

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

/// One series in a panel.
pub struct Line<'a> {
    pub label: &'a str,
    pub t: &'a [f64],
    pub v: &'a [f64],
    pub color: RGBColor,
}

/// One panel: a y axis shared by its lines; all panels share the time axis.
pub struct Panel<'a> {
    pub y_label: &'a str,
    pub lines: Vec<Line<'a>>,
}

pub const TRUTH: RGBColor = RGBColor(0, 0, 0);
pub const FUSED: RGBColor = RGBColor(214, 39, 40);
pub const BARO: RGBColor = RGBColor(31, 119, 180);
pub const OTHER: RGBColor = RGBColor(44, 160, 44);
pub const SMOOTHED: RGBColor = RGBColor(148, 103, 189);
pub const DELAYED: RGBColor = RGBColor(255, 127, 14);

fn register_fonts() {
    use std::sync::Once;
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A missing font only costs the labels, never the plot.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Keeps at most ~`max` points, preserving each bucket's min and max so spikes stay visible.
fn decimate(t: &[f64], v: &[f64], max: usize) -> Vec<(f64, f64)> {
    let n = t.len().min(v.len());
    if n <= max {
        return (0..n)
            .filter(|&i| v[i].is_finite())
            .map(|i| (t[i], v[i]))
            .collect();
    }
    let bucket = n.div_ceil(max / 2);
    let mut out = Vec::with_capacity(max + 2);
    for start in (0..n).step_by(bucket) {
        let end = (start + bucket).min(n);
        let (mut lo, mut hi) = (None::<usize>, None::<usize>);
        for i in start..end {
            if !v[i].is_finite() {
                continue;
            }
            if lo.is_none_or(|j| v[i] < v[j]) {
                lo = Some(i);
            }
            if hi.is_none_or(|j| v[i] > v[j]) {
                hi = Some(i);
            }
        }
        if let (Some(a), Some(b)) = (lo, hi) {
            let (a, b) = if a <= b { (a, b) } else { (b, a) };
            out.push((t[a], v[a]));
            if b != a {
                out.push((t[b], v[b]));
            }
        }
    }
    out
}

/// What a plot file is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// PNG or JPEG (by the extension).
    Bitmap,
    Svg,
}

/// The kind of image a plot path asks for, from its extension (any case):
/// `.png`, `.jpg`/`.jpeg` or `.svg`; anything else is an error naming the
/// path, given before any work is done.
pub fn image_kind(path: &Path) -> anyhow::Result<ImageKind> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("png" | "jpg" | "jpeg") => Ok(ImageKind::Bitmap),
        Some("svg") => Ok(ImageKind::Svg),
        _ => Err(anyhow!(
            "plot {}: name a .png, .jpg or .svg file (the name decides the format)",
            path.display()
        )),
    }
}

/// Writes `panels` stacked, sharing the time axis, as the file name's
/// format ([`image_kind`]).
pub fn plot_panels(path: &Path, title: &str, panels: &[Panel]) -> anyhow::Result<()> {
    let kind = image_kind(path)?;
    register_fonts();
    let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in panels {
        for l in &p.lines {
            if let (Some(a), Some(b)) = (l.t.first(), l.t.last()) {
                t0 = t0.min(*a);
                t1 = t1.max(*b);
            }
        }
    }
    if !(t0.is_finite() && t1 > t0) {
        return Err(anyhow!("nothing to plot in {}", path.display()));
    }
    let size = (1400, 320 * panels.len() as u32 + 60);
    match kind {
        ImageKind::Bitmap => draw(
            BitMapBackend::new(path, size).into_drawing_area(),
            path,
            title,
            panels,
            (t0, t1),
        ),
        ImageKind::Svg => draw(
            SVGBackend::new(path, size).into_drawing_area(),
            path,
            title,
            panels,
            (t0, t1),
        ),
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    path: &Path,
    title: &str,
    panels: &[Panel],
    (t0, t1): (f64, f64),
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let series: Vec<(Vec<(f64, f64)>, &Line)> = panel
            .lines
            .iter()
            .map(|l| (decimate(l.t, l.v, 4000), l))
            // a line with nothing to draw gets no legend entry either
            .filter(|(pts, _)| !pts.is_empty())
            .collect();
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for (pts, _) in &series {
            for &(_, y) in pts {
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if !(y0.is_finite() && y1.is_finite()) {
            continue;
        }
        let pad = ((y1 - y0) * 0.05).max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(panel.y_label)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()?;
        for (pts, l) in series {
            let color = l.color;
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
                .label(l.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
    }
    root.present()
        .with_context(|| format!("cannot write plot {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_name_picks_the_format_and_others_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let t = [0.0, 1.0, 2.0];
        let v = [0.0, 1.0, 0.5];
        let panels = [Panel {
            y_label: "height (m)",
            lines: vec![Line {
                label: "fused",
                t: &t,
                v: &v,
                color: FUSED,
            }],
        }];
        let png = dir.path().join("a.PNG");
        plot_panels(&png, "t", &panels).unwrap();
        assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");
        let jpg = dir.path().join("a.jpg");
        plot_panels(&jpg, "t", &panels).unwrap();
        assert_eq!(&std::fs::read(&jpg).unwrap()[..2], b"\xff\xd8");
        let svg = dir.path().join("a.svg");
        plot_panels(&svg, "t", &panels).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg") && text.contains("fused") && text.contains("polyline"));
        for bad in ["a", "a.gif", "a.csv"] {
            let p = dir.path().join(bad);
            let e = plot_panels(&p, "t", &panels).unwrap_err();
            assert!(e.to_string().contains(".png, .jpg or .svg"), "{e}");
            assert!(!p.exists());
        }
    }

    #[test]
    fn decimation_keeps_extremes() {
        let t: Vec<f64> = (0..100_000).map(|i| i as f64).collect();
        let mut v = vec![0.0; 100_000];
        v[54_321] = 7.0;
        v[99] = f64::NAN;
        let d = decimate(&t, &v, 1000);
        assert!(d.len() <= 1002);
        assert!(d.iter().any(|&(_, y)| y == 7.0));
        assert!(d.iter().all(|&(_, y)| y.is_finite()));
    }
}
