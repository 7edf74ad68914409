//! `plot RUN_DIR... --out FILE`: learning curves averaged over seeds (mean +- 1 std shading), one
//! panel per task and one colour per algorithm, as the paper's Figures 2-5, in PNG and SVG; a
//! Markdown table of final and max-of-mean returns; and, for runs that measured it, the
//! Figure-1-style bias plot (estimated vs true value over training, one panel per algorithm,
//! mean with a 95% confidence band over seeds; plain and, for soft agents, soft returns).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use bc3_core::stats;
use clap::Args;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::experiments::results::{
    RunResults, algo_order, env_order, find_runs, mean_ci95_over_seeds, mean_std_over_seeds,
};
use bc3_core::write_atomic;

/// Arguments of `plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run directories, or directories above them (e.g. runs/fig3).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output path without extension (an extension is dropped): writes FILE.png, FILE.svg, FILE.md
    /// and, if runs have bias.csv, FILE-bias.png / FILE-bias.svg (and FILE-bias-soft.* for
    /// agents with an entropy temperature).
    #[arg(long)]
    out: PathBuf,
    /// Figure title.
    #[arg(long)]
    title: Option<String>,
}

/// tab10, in the order algorithms are sorted (BC3, SAC, TD3, DDPG, others).
const COLOURS: [RGBColor; 10] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Fonts plotters' ab_glyph renderer can use: `$BC3_PLOT_FONT`, common system fonts, or the one
/// `scripts/bootstrap.sh` fetches into `.deps/fonts`.
pub(crate) fn register_font() -> Result<()> {
    // Once per process: plotters keeps the font for the process's lifetime, and each
    // registration would leak another copy of it.
    static REGISTERED: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    REGISTERED
        .get_or_init(|| find_and_register_font().map_err(|e| e.to_string()))
        .clone()
        .map_err(|e| anyhow!(e))
}

/// [`register_font`]'s search: the first TrueType font found among the candidates.
fn find_and_register_font() -> Result<()> {
    let mut candidates: Vec<PathBuf> = std::env::var_os("BC3_PLOT_FONT")
        .map(PathBuf::from)
        .into_iter()
        .collect();
    candidates.extend(
        [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
            "/System/Library/Fonts/Supplemental/Arial.ttf",
        ]
        .map(PathBuf::from),
    );
    candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/fonts/DejaVuSans.ttf"));
    for path in &candidates {
        if let Ok(bytes) = std::fs::read(path) {
            // plotters keeps fonts for the process lifetime.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return Ok(());
            }
        }
    }
    Err(anyhow!(
        "no TrueType font found for the plots (looked at $BC3_PLOT_FONT and {}): set BC3_PLOT_FONT=/path/to/font.ttf, \
         or run scripts/bootstrap.sh, which fetches DejaVuSans into .deps/fonts",
        candidates
            .iter()
            .skip(1)
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    ))
}

fn de<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing failed: {e}")
}

/// One curve of one panel: a label, its colour index, and `(x, mean, std)` points, the band
/// drawn at mean ± std unless `interval` gives each point's own `(low, high)` (an asymmetric
/// bootstrap interval).
pub(crate) struct Series {
    pub(crate) label: String,
    pub(crate) colour: usize,
    pub(crate) points: Vec<(f64, f64, f64)>,
    pub(crate) interval: Option<Vec<(f64, f64)>>,
}

impl Series {
    /// Each point's band, `(low, high)`.
    fn band(&self) -> Vec<(f64, f64)> {
        match &self.interval {
            Some(iv) => iv.clone(),
            None => self.points.iter().map(|p| (p.1 - p.2, p.1 + p.2)).collect(),
        }
    }
}

/// One panel: a title and its curves.
pub(crate) struct Panel {
    pub(crate) title: String,
    pub(crate) series: Vec<Series>,
}

/// Draws `panels` in a grid on `root`, with shared axes if `share_y`.
fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
    x_desc: &str,
    y_desc: &str,
    share_y: bool,
) -> Result<()> {
    root.fill(&WHITE).map_err(de)?;
    let body = root.titled(title, ("sans-serif", 22)).map_err(de)?;
    let cols = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(cols).max(1);
    let areas = body.split_evenly((rows, cols));
    let range = |ps: &[&Series]| {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (l, h) in ps.iter().flat_map(|s| s.band()) {
            lo = lo.min(l);
            hi = hi.max(h);
        }
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi - lo < 1e-9 {
            (lo - 1.0, hi + 1.0)
        } else {
            let pad = 0.05 * (hi - lo);
            (lo - pad, hi + pad)
        }
    };
    let all: Vec<&Series> = panels.iter().flat_map(|p| &p.series).collect();
    let shared = range(&all);
    for (area, panel) in areas.iter().zip(panels) {
        let series: Vec<&Series> = panel.series.iter().collect();
        let (y0, y1) = if share_y { shared } else { range(&series) };
        let x_of = |ps: &[&Series]| {
            ps.iter()
                .flat_map(|s| &s.points)
                .map(|p| p.0)
                .fold(0.0f64, f64::max)
                .max(1e-9)
        };
        let x1 = if share_y { x_of(&all) } else { x_of(&series) };
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..x1, y0..y1)
            .map_err(de)?;
        let x_fmt = |x: &f64| {
            if x1 >= 100.0 {
                format!("{x:.0}")
            } else if x1 >= 2.0 {
                format!("{x:.1}")
            } else {
                format!("{x:.2}")
            }
        };
        let y_fmt = |y: &f64| {
            if y1 - y0 >= 20.0 {
                format!("{y:.0}")
            } else if y1 - y0 >= 2.0 {
                format!("{y:.1}")
            } else {
                format!("{y:.3}")
            }
        };
        chart
            .configure_mesh()
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(de)?;
        for s in &series {
            let colour = COLOURS[s.colour % COLOURS.len()];
            let bounds = s.band();
            let mut band: Vec<(f64, f64)> = s.points.iter().zip(&bounds).map(|(p, b)| (p.0, b.1)).collect();
            band.extend(s.points.iter().zip(&bounds).rev().map(|(p, b)| (p.0, b.0)));
            chart
                .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.2).filled())))
                .map_err(de)?;
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().map(|p| (p.0, p.1)),
                    colour.stroke_width(2),
                ))
                .map_err(de)?
                .label(&s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
            // Sparse series (a few bias measurements) also get markers, so single points show.
            if s.points.len() < 30 {
                chart
                    .draw_series(s.points.iter().map(|p| Circle::new((p.0, p.1), 4, colour.filled())))
                    .map_err(de)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(de)?;
    }
    root.present().map_err(de)
}

/// Writes `stem.png` and `stem.svg`.
pub(crate) fn write_figure(
    stem: &Path,
    title: &str,
    panels: &[Panel],
    x_desc: &str,
    y_desc: &str,
    share_y: bool,
) -> Result<()> {
    register_font()?;
    let cols = panels.len().clamp(1, 3) as u32;
    let rows = panels.len().div_ceil(3).max(1) as u32;
    let size = ((520 * cols).max(800), 400 * rows + 40);
    for ext in ["png", "svg"] {
        let path = stem.with_extension(ext);
        // The PNG encoder picks its format from the extension: keep it last.
        let tmp = PathBuf::from(format!("{}.tmp.{ext}", stem.display()));
        if ext == "png" {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            draw_panels(&root, title, panels, x_desc, y_desc, share_y)?;
        } else {
            let root = SVGBackend::new(&tmp, size).into_drawing_area();
            draw_panels(&root, title, panels, x_desc, y_desc, share_y)?;
        }
        std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Steps on the x axis in millions when runs are long enough for that to read well.
fn x_scale(runs: &[RunResults]) -> (f64, &'static str) {
    let max = runs
        .iter()
        .flat_map(|r| r.eval.iter().map(|e| e.0).chain(r.bias.iter().map(|b| b.step)))
        .max()
        .unwrap_or(0);
    if max >= 100_000 {
        (1e-6, "environment steps (millions)")
    } else {
        (1.0, "environment steps")
    }
}

/// The Markdown table: per algorithm x task, final evaluation mean +- std over seeds and the
/// maximum over evaluations of the across-seed mean (TD3's Table 1 protocol).
pub fn markdown_table(groups: &BTreeMap<(String, String), Vec<&RunResults>>) -> String {
    let mut envs: Vec<&String> = groups.keys().map(|k| &k.0).collect();
    envs.sort_by_key(|e| env_order(e));
    envs.dedup();
    let mut algos: Vec<&String> = groups.keys().map(|k| &k.1).collect();
    algos.sort_by_key(|a| algo_order(a));
    algos.dedup();
    let mut md = String::from(
        "Final evaluation return, mean ± std over seeds (max of the across-seed mean curve in brackets; n = seeds).\n\n| algorithm |",
    );
    for e in &envs {
        let _ = write!(md, " {e} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(envs.len()));
    md.push('\n');
    for a in &algos {
        let _ = write!(md, "| {a} |");
        for e in &envs {
            let cell = groups.get(&((*e).clone(), (*a).clone())).and_then(|runs| {
                let curves: Vec<Vec<(u64, f64)>> = runs.iter().map(|r| r.eval.clone()).collect();
                let finals: Vec<f64> = runs.iter().filter_map(|r| r.eval.last().map(|e| e.1)).collect();
                if finals.is_empty() {
                    return None;
                }
                let (mean, std) = (stats::mean(&finals), stats::std(&finals));
                let max_of_mean = mean_std_over_seeds(&curves)
                    .iter()
                    .map(|p| p.1)
                    .fold(f64::NEG_INFINITY, f64::max);
                Some(if finals.len() == 1 {
                    // One seed has no spread: its return alone, not "± 0.0".
                    format!(" {mean:.1} ({max_of_mean:.1}; 1 seed) |")
                } else {
                    format!(" {mean:.1} ± {std:.1} ({max_of_mean:.1}; n = {}) |", finals.len())
                })
            });
            md.push_str(&cell.unwrap_or_else(|| " – |".into()));
        }
        md.push('\n');
    }
    md
}

/// Runs the command.
pub fn run(args: &PlotArgs) -> Result<()> {
    let runs = find_runs(&args.runs)?;
    plot_runs(&runs, &args.out, args.title.as_deref())
}

/// Every figure and the table of `runs` at `out` (extension dropped): `OUT.{png,svg,md}`, and
/// `OUT-bias*.{png,svg}` for runs with bias measurements.
pub fn plot_runs(runs: &[RunResults], out: &Path, title: Option<&str>) -> Result<()> {
    register_font()?;
    let stem = out.with_extension("");
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let (scale, x_desc) = x_scale(runs);
    let mut groups: BTreeMap<(String, String), Vec<&RunResults>> = BTreeMap::new();
    for r in runs {
        groups.entry((r.env.clone(), r.algo.clone())).or_default().push(r);
    }
    let mut algos: Vec<String> = groups.keys().map(|k| k.1.clone()).collect();
    algos.sort_by_key(|a| algo_order(a));
    algos.dedup();
    let colour_of = |a: &str| algos.iter().position(|x| x == a).unwrap_or(0);
    let mut envs: Vec<String> = groups.keys().map(|k| k.0.clone()).collect();
    envs.sort_by_key(|e| env_order(e));
    envs.dedup();

    let panels: Vec<Panel> = envs
        .iter()
        .map(|env| {
            let mut series: Vec<Series> = groups
                .iter()
                .filter(|((e, _), _)| e == env)
                .map(|((_, algo), rs)| {
                    let curves: Vec<Vec<(u64, f64)>> = rs.iter().map(|r| r.eval.clone()).collect();
                    Series {
                        label: format!("{algo} (n={})", rs.len()),
                        colour: colour_of(algo),
                        points: mean_std_over_seeds(&curves)
                            .into_iter()
                            .map(|(s, m, sd)| (s as f64 * scale, m, sd))
                            .collect(),
                        interval: None,
                    }
                })
                .collect();
            series.sort_by_key(|s| s.colour);
            Panel {
                title: env.clone(),
                series,
            }
        })
        .collect();
    let title = title.unwrap_or("Evaluation return (mean ± 1 std over seeds)");
    write_figure(&stem, title, &panels, x_desc, "average return", false)?;
    let md_path = stem.with_extension("md");
    write_atomic(&md_path, markdown_table(&groups).as_bytes())?;
    println!("wrote {}", md_path.display());

    // Figure 1: estimated vs true value, one panel per algorithm (and task), shared axes; the
    // plain return (the paper's) and, when a run has alpha > 0, the soft return as well.
    let with_bias: Vec<&RunResults> = runs.iter().filter(|r| !r.bias.is_empty()).collect();
    if !with_bias.is_empty() {
        let soft = with_bias.iter().any(|r| r.bias.iter().any(|b| b.alpha > 0.0));
        write_bias_figure(&with_bias, &stem, scale, x_desc, false)?;
        if soft {
            write_bias_figure(&with_bias, &stem, scale, x_desc, true)?;
        }
    }
    Ok(())
}

/// `STEM-bias.{png,svg}` (critic estimate vs plain discounted return) or, with `soft`,
/// `STEM-bias-soft.{png,svg}` (vs the entropy-augmented return a soft critic estimates): mean
/// over seeds with a 95% confidence band (Student's t over seeds).
fn write_bias_figure(runs: &[&RunResults], stem: &Path, scale: f64, x_desc: &str, soft: bool) -> Result<()> {
    let mut bias_groups: BTreeMap<(usize, String, String), Vec<&RunResults>> = BTreeMap::new();
    for r in runs {
        bias_groups
            .entry((algo_order(&r.algo).0, r.algo.clone(), r.env.clone()))
            .or_default()
            .push(r);
    }
    let panels: Vec<Panel> = bias_groups
        .iter()
        .map(|((_, algo, env), rs)| {
            let curve = |f: &dyn Fn(&crate::experiments::results::BiasRow) -> f64| -> Vec<(f64, f64, f64)> {
                let curves: Vec<Vec<(u64, f64)>> = rs
                    .iter()
                    .map(|r| r.bias.iter().map(|b| (b.step, f(b))).collect())
                    .collect();
                mean_ci95_over_seeds(&curves)
                    .into_iter()
                    .map(|(s, m, half)| (s as f64 * scale, m, half))
                    .collect()
            };
            let truth = if soft {
                Series {
                    label: "true value (soft Monte-Carlo return)".into(),
                    colour: 1,
                    points: curve(&|b| b.soft_true_value),
                    interval: None,
                }
            } else {
                Series {
                    label: "true value (Monte-Carlo return)".into(),
                    colour: 1,
                    points: curve(&|b| b.true_value),
                    interval: None,
                }
            };
            let mut series = vec![
                Series {
                    label: "own estimate (target rule)".into(),
                    colour: 0,
                    points: curve(&|b| b.estimate),
                    interval: None,
                },
                truth,
            ];
            // The member mean (one estimator for all algorithms), where it differs from the
            // agent's own (min-of-2 rules) and was measured.
            let differs = rs
                .iter()
                .flat_map(|r| &r.bias)
                .any(|b| b.mean_estimate.is_finite() && (b.mean_estimate - b.estimate).abs() > 1e-9);
            if differs {
                series.push(Series {
                    label: "mean of all critics".into(),
                    colour: 2,
                    points: curve(&|b| b.mean_estimate),
                    interval: None,
                });
            }
            Panel {
                title: format!("{algo} on {env} (n={})", rs.len()),
                series,
            }
        })
        .collect();
    let (suffix, title, y_desc) = if soft {
        (
            "-bias-soft",
            "Estimated vs true soft Q value (mean, 95% CI over seeds)",
            "Q value (entropy-augmented return)",
        )
    } else {
        (
            "-bias",
            "Estimated vs true Q value of sampled state-action pairs (mean, 95% CI over seeds)",
            "Q value (discounted return)",
        )
    };
    write_figure(
        &PathBuf::from(format!("{}{suffix}", stem.display())),
        title,
        &panels,
        x_desc,
        y_desc,
        true,
    )
}
