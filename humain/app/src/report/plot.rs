//! Line charts (loss curves, metric comparisons) rendered to PNG with the canvas.

use super::canvas::{Canvas, Color, BLACK, GREY, LIGHT_GREY, PALETTE, WHITE};
use crate::Result;
use std::path::Path;

pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Plot log10(y) (losses span decades); non-positive values are dropped.
    pub log_y: bool,
}

/// About `n` round tick values covering [lo, hi].
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    // Negated on purpose: NaN bounds take this branch too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(hi > lo) {
        return vec![lo];
    }
    let raw = (hi - lo) / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 * step {
        out.push(t);
        t += step;
    }
    out
}

fn label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-2 {
        format!("{v:.0e}")
    } else if v.fract().abs() < 1e-9 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

impl LineChart {
    pub fn render(&self, w: u32, h: u32) -> Canvas {
        let mut c = Canvas::new(w, h, WHITE);
        let (left, right, top, bottom) = (70i64, 20i64, 30i64, 50i64);
        let (pw, ph) = (c.width() - left - right, c.height() - top - bottom);
        let tf = |y: f64| if self.log_y { y.log10() } else { y };
        let pts: Vec<Vec<(f64, f64)>> = self
            .series
            .iter()
            .map(|s| {
                s.points
                    .iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite() && (!self.log_y || p.1 > 0.0))
                    .map(|&(x, y)| (x, tf(y)))
                    .collect()
            })
            .collect();
        let all: Vec<&(f64, f64)> = pts.iter().flatten().collect();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &all {
            x0 = x0.min(p.0);
            x1 = x1.max(p.0);
            y0 = y0.min(p.1);
            y1 = y1.max(p.1);
        }
        if all.is_empty() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        if y1 <= y0 {
            y1 = y0 + 1.0;
        }
        let pad = (y1 - y0) * 0.05;
        let (y0, y1) = (y0 - pad, y1 + pad);
        let sx = |x: f64| left as f64 + (x - x0) / (x1 - x0) * pw as f64;
        let sy = |y: f64| (top + ph) as f64 - (y - y0) / (y1 - y0) * ph as f64;
        // Grid and tick labels.
        for t in ticks(y0, y1, 5) {
            let y = sy(t);
            c.line((left as f64, y), ((left + pw) as f64, y), 1, LIGHT_GREY);
            let s = if self.log_y {
                label(10f64.powf(t))
            } else {
                label(t)
            };
            c.text(
                left - 6 - Canvas::text_width(&s, 1),
                y as i64 - 4,
                &s,
                1,
                BLACK,
            );
        }
        for t in ticks(x0, x1, 6) {
            let x = sx(t);
            c.line((x, top as f64), (x, (top + ph) as f64), 1, LIGHT_GREY);
            let s = label(t);
            c.text(
                x as i64 - Canvas::text_width(&s, 1) / 2,
                top + ph + 6,
                &s,
                1,
                BLACK,
            );
        }
        c.line(
            (left as f64, (top + ph) as f64),
            ((left + pw) as f64, (top + ph) as f64),
            1,
            GREY,
        );
        c.line(
            (left as f64, top as f64),
            (left as f64, (top + ph) as f64),
            1,
            GREY,
        );
        for (i, s) in pts.iter().enumerate() {
            let col: Color = PALETTE[i % PALETTE.len()];
            for win in s.windows(2) {
                c.line(
                    (sx(win[0].0), sy(win[0].1)),
                    (sx(win[1].0), sy(win[1].1)),
                    2,
                    col,
                );
            }
            if s.len() == 1 {
                c.circle(sx(s[0].0), sy(s[0].1), 3.0, col);
            }
        }
        // Title, axis labels, legend.
        c.text(left, 8, &self.title, 2, BLACK);
        let xl = &self.x_label;
        c.text(
            left + pw / 2 - Canvas::text_width(xl, 1) / 2,
            top + ph + 24,
            xl,
            1,
            BLACK,
        );
        let yl = if self.log_y {
            format!("{} (log)", self.y_label)
        } else {
            self.y_label.clone()
        };
        c.text(4, top + ph + 24, &yl, 1, BLACK);
        for (i, s) in self.series.iter().enumerate() {
            let (lx, ly) = (left + pw - 170, top + 8 + i as i64 * 14);
            c.fill_rect(lx, ly + 2, lx + 14, ly + 6, PALETTE[i % PALETTE.len()]);
            c.text(lx + 20, ly, &s.name, 1, BLACK);
        }
        c
    }

    pub fn save_png(&self, path: &Path, w: u32, h: u32) -> Result<()> {
        self.render(w, h).save_png(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            ticks(0.0, 1.0, 5),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        let t = ticks(-3.7, 12.2, 4);
        assert!(t.first().unwrap() >= &-3.7 && t.last().unwrap() <= &12.2 && t.len() >= 3);
    }

    #[test]
    fn a_chart_draws_its_series_in_colour() {
        let chart = LineChart {
            title: "loss".into(),
            x_label: "step".into(),
            y_label: "mse".into(),
            series: vec![Series {
                name: "train".into(),
                points: (1..50).map(|i| (i as f64, 1.0 / i as f64)).collect(),
            }],
            log_y: true,
        };
        let c = chart.render(400, 300);
        let blue = c.img.pixels().filter(|p| p.0 == PALETTE[0]).count();
        assert!(blue > 100, "the series is drawn ({blue} pixels)");
    }
}

#[cfg(test)]
mod look {
    #[test]
    #[ignore = "writes /tmp/chart.png for a human to look at"]
    fn write_example_chart() {
        use super::*;
        let chart = LineChart {
            title: "Teacher training".into(),
            x_label: "epoch".into(),
            y_label: "loss".into(),
            series: vec![
                Series {
                    name: "train".into(),
                    points: (1..60).map(|i| (i as f64, 2.0 / i as f64 + 0.05)).collect(),
                },
                Series {
                    name: "validation".into(),
                    points: (1..60).map(|i| (i as f64, 2.2 / i as f64 + 0.08)).collect(),
                },
            ],
            log_y: true,
        };
        chart
            .save_png(std::path::Path::new("/tmp/chart.png"), 640, 400)
            .unwrap();
    }
}
