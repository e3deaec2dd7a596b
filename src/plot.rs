//! Multi-panel time-series plots (PNG, JPEG or SVG, by the file name)
//! shared by `eval` and the benchmarks.

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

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

/// The title's font size, px, and the least it is shrunk to before it is
/// put on more lines.
const TITLE_PX: u32 = 26;
const TITLE_MIN_PX: u32 = 20;
/// Kept clear at each side of the title, px.
const TITLE_SIDE_PX: u32 = 20;

/// Width of `text` in the title's font at `px`, px (a missing font: an
/// estimate, so the title is still fitted).
fn title_width(text: &str, px: u32) -> u32 {
    register_fonts();
    ("sans-serif", px)
        .into_font()
        .box_size(text)
        .map(|(w, _)| w)
        .unwrap_or(text.chars().count() as u32 * px * 6 / 10)
}

/// `title` fitted to `width` px: on one line at the largest size from
/// [`TITLE_PX`] down to [`TITLE_MIN_PX`] that fits, else broken after its
/// "; " (then its spaces) into the fewest lines that fit at [`TITLE_PX`]
/// or less. Drawn at 26 px on one line, a title of two estimates ran off
/// both ends of the 1400 px plot, the recording's name with it.
fn fit_title(title: &str, width: u32) -> (Vec<String>, u32) {
    for px in (TITLE_MIN_PX..=TITLE_PX).rev() {
        if title_width(title, px) <= width {
            return (vec![title.to_string()], px);
        }
    }
    let mut px = TITLE_PX;
    loop {
        let lines = wrap(title, px, width);
        let fits = lines.iter().all(|l| title_width(l, px) <= width);
        if fits || px <= 10 {
            return (lines, px);
        }
        px -= 2;
    }
}

/// `text` in lines of at most `width` px at `px`: broken after a "; "
/// where it can be, after a space where a part is too long alone.
fn wrap(text: &str, px: u32, width: u32) -> Vec<String> {
    fn add(lines: &mut Vec<String>, piece: &str, px: u32, width: u32) {
        match lines.last_mut() {
            Some(last) if title_width(&format!("{last} {piece}"), px) <= width => {
                last.push(' ');
                last.push_str(piece);
            }
            _ => lines.push(piece.to_string()),
        }
    }
    let mut lines = Vec::new();
    let parts: Vec<&str> = text.split("; ").collect();
    for (i, part) in parts.iter().enumerate() {
        // the ";" stays with the part before the break
        let part = if i + 1 < parts.len() {
            format!("{part};")
        } else {
            part.to_string()
        };
        if title_width(&part, px) <= width {
            add(&mut lines, &part, px, width);
        } else {
            // too long alone: it starts a line, filled word by word
            let mut words = part.split(' ');
            lines.push(words.next().unwrap_or_default().to_string());
            for w in words {
                add(&mut lines, w, px, width);
            }
        }
    }
    lines
}

/// Draws `title` (fitted, [`fit_title`]) across the top of `root`: the
/// area below it.
fn titled<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
) -> anyhow::Result<DrawingArea<DB, Shift>>
where
    DB::ErrorType: 'static,
{
    let (w, _) = root.dim_in_pixel();
    let (lines, px) = fit_title(title, w.saturating_sub(2 * TITLE_SIDE_PX));
    let style =
        TextStyle::from(("sans-serif", px).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    let line_h = (px * 5 / 4) as i32;
    let pad = 5;
    for (i, l) in lines.iter().enumerate() {
        root.draw_text(l, &style, (w as i32 / 2, pad + i as i32 * line_h))?;
    }
    let top = 2 * pad + lines.len() as i32 * line_h;
    Ok(root.margin(top, 0, 0, 0))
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
    let root = titled(root, title)?;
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

    /// The title of `eval --compare --plot` (26 px on one line) ran off both
    /// ends of the plot; fitted, every line is within the width at the size
    /// drawn, and nothing of it is lost.
    #[test]
    fn the_title_fits_the_width() {
        let width = 1400 - 2 * TITLE_SIDE_PX;
        let short = "stairs.csv: fused RMS 0.031 m, max 0.104 m; barometer only RMS 0.092 m";
        // the tester's: ran off both ends at 26 px
        let both = "stairs.csv: fused RMS 0.031 m, max 0.104 m; barometer only RMS 0.092 m; stairs_smoothed.est RMS 0.008 m, max 0.021 m";
        assert!(
            title_width(both, TITLE_PX) > width,
            "the case: it did not fit"
        );
        let long = "stairs_phone_seed_1_recorded_at_home.csv: fused RMS 0.031 m, max 0.104 m; barometer only RMS 0.092 m; stairs_phone_seed_1_smoothed_lag_10.est RMS 0.008 m, max 0.021 m";
        assert!(
            title_width(long, TITLE_MIN_PX) > width,
            "too long for one line"
        );
        for (title, lines) in [(short, 1), (both, 1), (long, 2)] {
            let (fitted, px) = fit_title(title, width);
            assert_eq!(fitted.len(), lines, "{fitted:?}");
            assert!(px >= TITLE_MIN_PX, "{px} px");
            for l in &fitted {
                assert!(title_width(l, px) <= width, "{l:?} at {px} px");
            }
            assert_eq!(fitted.join(" "), title);
        }
        assert_eq!(fit_title(short, width).1, TITLE_PX);
        // one word wider than the plot: the rest still on lines that fit
        let word = "x".repeat(200);
        let (fitted, px) = fit_title(&format!("{word}: fused RMS 0.031 m"), 600);
        assert!(fitted.len() >= 2 && px >= 10, "{fitted:?}");
        assert!(
            fitted[1..].iter().all(|l| title_width(l, px) <= 600),
            "{fitted:?}"
        );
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
