//! `inspect --plots`: SVG line charts of a dataset, drawn directly (no plotting dependency):
//! per task the hand and foot trajectories of every episode (x, y and z against time, the
//! paper's figure 4, top), and per search the best score against the nodes evaluated.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use datasets::lerobot::Dataset;

/// One line of a panel.
struct Series {
    colour: &'static str,
    points: Vec<(f64, f64)>,
}

/// One panel: axes, lines and labels.
struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
}

const W: f64 = 720.0;
const H: f64 = 220.0;
const MARGIN: (f64, f64, f64, f64) = (60.0, 20.0, 30.0, 40.0); // left, right, top, bottom

fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    // Multiples of the step, not a running sum (which drifts off round numbers).
    let first = (lo / step).ceil() as i64;
    (first..)
        .map(|k| k as f64 * step)
        .take_while(|t| *t <= hi + 1e-9 * span)
        .collect()
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// `panels` stacked, with a legend line at the top.
fn svg(panels: &[Panel], legend: &[(&str, &str)]) -> String {
    let total_h = 30.0 + H * panels.len() as f64;
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{total_h}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    let mut lx = MARGIN.0;
    for (name, colour) in legend {
        let _ = writeln!(
            s,
            "<line x1=\"{lx}\" y1=\"15\" x2=\"{}\" y2=\"15\" stroke=\"{colour}\" stroke-width=\"2\"/><text x=\"{}\" y=\"19\">{}</text>",
            lx + 18.0,
            lx + 22.0,
            esc(name)
        );
        lx += 30.0 + 7.0 * name.len() as f64;
    }
    for (k, p) in panels.iter().enumerate() {
        let top = 30.0 + H * k as f64;
        let (x0, x1) = (MARGIN.0, W - MARGIN.1);
        let (y0, y1) = (top + MARGIN.2, top + H - MARGIN.3);
        let pts = p.series.iter().flat_map(|l| l.points.iter());
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts {
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y);
            ymax = ymax.max(y);
        }
        if xmin > xmax {
            (xmin, xmax, ymin, ymax) = (0.0, 1.0, 0.0, 1.0);
        }
        if ymax - ymin < 1e-9 {
            (ymin, ymax) = (ymin - 0.5, ymax + 0.5);
        }
        if xmax - xmin < 1e-9 {
            xmax = xmin + 1.0;
        }
        let sx = |x: f64| x0 + (x - xmin) / (xmax - xmin) * (x1 - x0);
        let sy = |y: f64| y1 - (y - ymin) / (ymax - ymin) * (y1 - y0);
        let _ = writeln!(
            s,
            "<text x=\"{x0}\" y=\"{}\" font-weight=\"bold\">{}</text>",
            top + 18.0,
            esc(&p.title)
        );
        let _ = writeln!(
            s,
            "<rect x=\"{x0}\" y=\"{y0}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#888\"/>",
            x1 - x0,
            y1 - y0
        );
        for t in ticks(xmin, xmax) {
            let _ = writeln!(
                s,
                "<line x1=\"{0}\" y1=\"{y1}\" x2=\"{0}\" y2=\"{1}\" stroke=\"#888\"/><text x=\"{0}\" y=\"{2}\" text-anchor=\"middle\">{3}</text>",
                sx(t),
                y1 + 4.0,
                y1 + 16.0,
                fmt_tick(t)
            );
        }
        for t in ticks(ymin, ymax) {
            let _ = writeln!(
                s,
                "<line x1=\"{0}\" y1=\"{1}\" x2=\"{x0}\" y2=\"{1}\" stroke=\"#888\"/><text x=\"{2}\" y=\"{3}\" text-anchor=\"end\">{4}</text>",
                x0 - 4.0,
                sy(t),
                x0 - 6.0,
                sy(t) + 4.0,
                fmt_tick(t)
            );
        }
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            (x0 + x1) / 2.0,
            y1 + 30.0,
            esc(&p.x_label)
        );
        let _ = writeln!(
            s,
            "<text x=\"14\" y=\"{0}\" transform=\"rotate(-90 14 {0})\" text-anchor=\"middle\">{1}</text>",
            (y0 + y1) / 2.0,
            esc(&p.y_label)
        );
        for l in &p.series {
            if l.points.is_empty() {
                continue;
            }
            let mut d = String::new();
            for (i, &(x, y)) in l.points.iter().enumerate() {
                let _ = write!(
                    d,
                    "{}{:.1},{:.1}",
                    if i == 0 { "M" } else { " L" },
                    sx(x),
                    sy(y)
                );
            }
            let _ = writeln!(
                s,
                "<path d=\"{d}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.2\" stroke-opacity=\"0.8\"/>",
                l.colour
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

fn fmt_tick(t: f64) -> String {
    let r = (t * 1000.0).round() / 1000.0;
    if r == r.trunc() {
        format!("{r:.0}")
    } else {
        format!("{r}")
    }
}

/// The end effectors plotted, with their bodies and colours.
const EFFECTORS: [(&str, &str, &str); 4] = [
    ("left foot", "left_ankle_roll_link", "#1f77b4"),
    ("right foot", "right_ankle_roll_link", "#ff7f0e"),
    ("left hand", "left_wrist_yaw_link", "#2ca02c"),
    ("right hand", "right_wrist_yaw_link", "#d62728"),
];

fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '.'
            }
        })
        .collect()
}

/// Writes the plots of the dataset at `dir` into `out`; returns the files.
pub fn plots(dir: &Path, out: &Path) -> Result<Vec<PathBuf>, String> {
    let ds = Dataset::open(dir)?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut files = Vec::new();
    if let Some(robot) = &ds.robot {
        let bodies: Vec<Option<usize>> = EFFECTORS
            .iter()
            .map(|(_, b, _)| robot.body_names.iter().position(|n| n == b))
            .collect();
        // Per task (in order), the x, y and z panels; every episode adds its series.
        let mut tasks: BTreeMap<&str, Vec<Panel>> = BTreeMap::new();
        let nb = robot.body_names.len();
        ds.each_episode(|e, batches| {
            let task = ds.episodes[e].0.task_id.as_str();
            let panels = tasks.entry(task).or_insert_with(|| {
                ["x", "y", "z"]
                    .iter()
                    .map(|a| Panel {
                        title: format!("{task}: {a} of the feet and hands, every episode"),
                        x_label: "t (s)".into(),
                        y_label: format!("{a} (m)"),
                        series: Vec::new(),
                    })
                    .collect()
            });
            let mut pos = Vec::new();
            let mut t = Vec::new();
            for b in &batches {
                pos.extend(datasets::frames::f64_column(b, "body_pos_w")?.0);
                t.extend(datasets::frames::f64_column(b, "timestamp")?.0);
            }
            if pos.len() != t.len() * nb * 3 {
                return Err(format!(
                    "episode {e}: body_pos_w holds {} values for {} frames of {nb} bodies",
                    pos.len(),
                    t.len()
                ));
            }
            for (k, (_, _, colour)) in EFFECTORS.iter().enumerate() {
                let Some(b) = bodies[k] else { continue };
                for (axis, panel) in panels.iter_mut().enumerate() {
                    panel.series.push(Series {
                        colour,
                        points: t
                            .iter()
                            .enumerate()
                            .map(|(i, &ti)| (ti, pos[(i * nb + b) * 3 + axis]))
                            .collect(),
                    });
                }
            }
            Ok(())
        })?;
        let legend: Vec<(&str, &str)> = EFFECTORS.iter().map(|(n, _, c)| (*n, *c)).collect();
        for (task, panels) in &tasks {
            let path = out.join(format!("{}_end_effectors.svg", slug(task)));
            datasets::io::write_atomic(&path, svg(panels, &legend).as_bytes())?;
            files.push(path);
        }
    }
    // Best score against nodes, per search.
    let nodes_dir = dir.join("meta/nodes");
    let mut searches: Vec<PathBuf> = match std::fs::read_dir(&nodes_dir) {
        Ok(d) => d
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
            .collect(),
        Err(_) => Vec::new(),
    };
    searches.sort();
    for p in searches {
        let mut rows = datasets::nodes::read_summary(&p)?;
        rows.sort_by_key(|r| r.node_id);
        let mut best = f64::NEG_INFINITY;
        let mut points = Vec::new();
        let mut children = 0usize;
        // One point per evaluated child: a repeat spent no evaluation.
        for r in &rows {
            best = best.max(r.score);
            if r.evaluated() {
                children += 1;
                points.push((children as f64, best));
            }
        }
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let panel = Panel {
            title: format!("{name}: best score so far"),
            x_label: "nodes evaluated".into(),
            y_label: "score".into(),
            series: vec![Series {
                colour: "#1f77b4",
                points,
            }],
        };
        let path = out.join(format!("{}_best_score.svg", slug(&name)));
        datasets::io::write_atomic(
            &path,
            svg(&[panel], &[("best score", "#1f77b4")]).as_bytes(),
        )?;
        files.push(path);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let t = ticks(0.0, 1.0);
        assert_eq!(t.len(), 6);
        assert!(
            t.iter()
                .enumerate()
                .all(|(k, x)| (x - 0.2 * k as f64).abs() < 1e-12),
            "{t:?}"
        );
        // A span of 3.27 over five ticks wants a step of 0.654: the next round step is 1.
        assert_eq!(ticks(-0.37, 2.9), vec![0.0, 1.0, 2.0]);
        assert_eq!(ticks(0.0, 1.0e-3).len(), 6);
    }

    #[test]
    fn a_chart_has_one_path_per_series_and_escapes_its_text() {
        let p = Panel {
            title: "a < b".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Series {
                    colour: "red",
                    points: vec![(0.0, 0.0), (1.0, 2.0)],
                },
                Series {
                    colour: "blue",
                    points: vec![(0.0, 1.0), (1.0, 1.0)],
                },
            ],
        };
        let s = svg(&[p], &[("r", "red")]);
        assert_eq!(s.matches("<path").count(), 2);
        assert!(s.contains("a &lt; b") && !s.contains("a < b"));
        assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
    }
}
