//! The Rerun sink: every scalar under `train/...`, `eval/...`, `bias/...` on the timelines
//! `env_step` (and `update` for update scalars), and recorded rollouts as 3-D body poses under
//! `rollout/<body>` on a `rollout_step` timeline, sent column-wise.
//!
//! Every mode writes the run directory's `run.rrd`: a gRPC stream to a dead port accepts every
//! call and loses the data at flush, so the file is the record and the stream only the view.
//! Anything started here binds 127.0.0.1.

use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use bc3_agents::{Event, EventSink, Rollout};
use bc3_core::{GeomKind, GeomShape};
use rerun::blueprint::{Blueprint, Grid, Spatial3DView, TimePanel, TimeSeriesView};
use rerun::external::re_uri::ProxyUri;
use rerun::sink::{FileSink as RrdFileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeColumn};

/// The viewer's default gRPC port (`rerun` listens there).
pub const DEFAULT_PORT: u16 = 9876;

/// Where the stream goes besides `run.rrd`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunMode {
    /// Only the run directory's `run.rrd`.
    Save,
    /// Also stream to a viewer at this `rerun+http://HOST:PORT/proxy` URL.
    Connect(String),
    /// Start a viewer (the `rerun` binary on PATH, bound to 127.0.0.1) and stream to it.
    Spawn,
    /// No Rerun recording at all.
    Off,
}

impl FromStr for RerunMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "save" => Ok(Self::Save),
            "spawn" => Ok(Self::Spawn),
            "off" | "none" => Ok(Self::Off),
            "connect" => Ok(Self::Connect(default_url())),
            _ => match s.strip_prefix("connect=") {
                Some(url) if !url.is_empty() => Ok(Self::Connect(normalise_url(url))),
                _ => Err(format!(
                    "unknown --rerun mode '{s}': use save, spawn, connect, connect=URL (e.g. \
                     connect=rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy) or off"
                )),
            },
        }
    }
}

fn default_url() -> String {
    format!("rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy")
}

/// Accepts `HOST:PORT`, `http://HOST:PORT`, or a full `rerun+http://HOST:PORT/proxy` URL.
fn normalise_url(url: &str) -> String {
    let url = url.trim_end_matches('/');
    if url.starts_with("rerun") {
        return url.to_owned();
    }
    let host = url.trim_start_matches("http://");
    format!("rerun+http://{host}/proxy")
}

/// `HOST:PORT` of a `rerun+http://HOST:PORT/proxy` URL.
fn socket_of(url: &str) -> Option<SocketAddr> {
    let rest = url.split("://").nth(1)?;
    let host_port = rest.split('/').next()?;
    host_port.to_socket_addrs().ok()?.next()
}

fn reachable(addr: SocketAddr) -> bool {
    TcpStream::connect_timeout(&addr, Duration::from_millis(800)).is_ok()
}

/// The `rerun` viewer binary: on PATH, else the one `scripts/bootstrap.sh --rerun` installs.
fn viewer_binary() -> Option<PathBuf> {
    let on_path =
        std::env::var_os("PATH").and_then(|p| std::env::split_paths(&p).map(|d| d.join("rerun")).find(|f| f.is_file()));
    on_path.or_else(|| {
        let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.deps/rerun-venv/bin/rerun");
        venv.is_file().then_some(venv)
    })
}

/// Starts the `rerun` viewer on 127.0.0.1; its URL, or why not.
fn spawn_viewer() -> Result<String, String> {
    let url = default_url();
    if socket_of(&url).is_some_and(reachable) {
        return Ok(url); // one is already running: use it
    }
    let exe = viewer_binary().ok_or_else(|| {
        "no `rerun` binary on PATH (scripts/bootstrap.sh --rerun, or pip install rerun-sdk==0.36.3)".to_owned()
    })?;
    let opts = rerun::SpawnOptions {
        port: DEFAULT_PORT,
        executable_path: Some(exe.display().to_string()),
        extra_args: vec!["--bind".into(), "127.0.0.1".into()],
        ..Default::default()
    };
    rerun::spawn(&opts).map_err(|e| e.to_string())?;
    if socket_of(&url).is_some_and(reachable) {
        Ok(url)
    } else {
        Err("the viewer did not start listening (no display?)".into())
    }
}

/// Streams training events into a Rerun recording; a failing viewer never stops training.
pub struct RerunSink {
    rec: RecordingStream,
    path: PathBuf,
    decimate: u64,
    geoms_logged: bool,
}

impl RerunSink {
    /// Opens the recording: always `dir/run.rrd`, plus the viewer `mode` asks for. Returns
    /// `None` for [`RerunMode::Off`].
    pub fn new(mode: &RerunMode, dir: &Path, recording_name: &str, decimate: u64) -> Result<Option<Self>> {
        let path = dir.join("run.rrd");
        let stream_to = match mode {
            RerunMode::Off => return Ok(None),
            RerunMode::Save => None,
            RerunMode::Connect(url) => {
                if socket_of(url).is_some_and(reachable) {
                    Some(url.clone())
                } else {
                    eprintln!(
                        "rerun: no viewer reachable at {url}; training goes on, recording to {} only",
                        path.display()
                    );
                    None
                }
            }
            RerunMode::Spawn => match spawn_viewer() {
                Ok(url) => Some(url),
                Err(why) => {
                    eprintln!(
                        "rerun: could not start a viewer ({why}); training goes on, recording to {} only",
                        path.display()
                    );
                    None
                }
            },
        };
        // Appending to an existing recording (a resumed run) is not possible: keep the old one.
        if path.exists() {
            let mut i = 1;
            let old = loop {
                let p = dir.join(format!("run.{i}.rrd"));
                if !p.exists() {
                    break p;
                }
                i += 1;
            };
            std::fs::rename(&path, &old).with_context(|| format!("keeping {}", path.display()))?;
        }
        let file = RrdFileSink::new(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut sinks: Vec<Box<dyn LogSink>> = vec![Box::new(file)];
        if let Some(url) = &stream_to {
            let uri = ProxyUri::from_str(url).with_context(|| format!("invalid Rerun URL {url}"))?;
            sinks.push(Box::new(GrpcSink::new(uri)));
        }
        let rec = RecordingStreamBuilder::new("bc3")
            .recording_name(recording_name)
            .set_sinks(sinks)
            .context("starting the Rerun recording")?;
        if let Some(url) = &stream_to {
            eprintln!("rerun: streaming to {url} and recording to {}", path.display());
        }
        blueprint()
            .send(&rec, Default::default())
            .context("sending the Rerun blueprint")?;
        rec.log_static("rollout", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        Ok(Some(Self {
            rec,
            path,
            decimate: decimate.max(1),
            geoms_logged: false,
        }))
    }

    /// The recording file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn scalar(&self, entity: &str, value: f64) -> Result<()> {
        if value.is_finite() {
            self.rec.log(entity, &rerun::Scalars::single(value))?;
        }
        Ok(())
    }

    fn write(&mut self, event: &Event) -> Result<()> {
        match event {
            Event::Update { step, update, metrics } if update % self.decimate == 0 => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.rec.set_time_sequence("update", *update as i64);
                for (name, value) in metrics.scalars() {
                    self.scalar(&format!("train/{name}"), value)?;
                }
            }
            Event::Episode { step, ret, len } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("train/episode_return", *ret)?;
                self.scalar("train/episode_length", f64::from(*len))?;
            }
            Event::Evaluation { step, mean, std, .. } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("eval/mean_return", *mean)?;
                self.scalar("eval/std_return", *std)?;
            }
            Event::Throughput { step, steps_per_s } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("train/steps_per_s", *steps_per_s)?;
            }
            Event::Bias { step, report } => {
                self.rec.set_time_sequence("env_step", *step as i64);
                self.scalar("bias/estimate", report.estimate)?;
                self.scalar("bias/true_value", report.true_value)?;
                self.scalar("bias/bias", report.bias)?;
                self.scalar("bias/normalized_bias", report.normalized_bias_mean)?;
                self.scalar("bias/soft_true_value", report.soft_true_value)?;
                self.scalar("bias/soft_bias", report.soft_bias)?;
            }
            Event::Rollout { step, rollout } => self.rollout(*step, rollout)?,
            _ => {}
        }
        Ok(())
    }

    /// Logs the geoms once (static, in body frames) and the episode's body poses as columns.
    fn rollout(&mut self, step: u64, r: &Rollout) -> Result<()> {
        if r.frames.is_empty() {
            return Ok(());
        }
        let name = |b: usize| -> String {
            let n = r.body_names.get(b).cloned().unwrap_or_else(|| format!("body{b}"));
            if n.is_empty() { format!("body{b}") } else { n }
        };
        if !self.geoms_logged {
            self.geoms_logged = true;
            for g in &r.geoms {
                log_geom(&self.rec, &format!("rollout/{}/{}", name(g.body), g.name), g)?;
            }
        }
        let frames = r.frames.len();
        for b in 0..r.frames[0].len() {
            let entity = format!("rollout/{}", name(b));
            let translations: Vec<[f32; 3]> = r.frames.iter().map(|f| f[b].pos.map(|v| v as f32)).collect();
            let quats: Vec<rerun::Quaternion> = r
                .frames
                .iter()
                .map(|f| rerun::Quaternion::from_wxyz(f[b].quat.map(|v| v as f32)))
                .collect();
            let columns = rerun::Transform3D::update_fields()
                .with_many_translation(translations)
                .with_many_quaternion(quats)
                .columns_of_unit_batches()?;
            self.rec.send_columns(
                entity,
                [
                    TimeColumn::new_sequence("rollout_step", 0..frames as i64),
                    TimeColumn::new_sequence("env_step", std::iter::repeat_n(step as i64, frames)),
                ],
                columns,
            )?;
        }
        self.rec.set_time_sequence("env_step", step as i64);
        self.scalar("eval/rollout_return", r.ret)?;
        Ok(())
    }

    /// Flushes to the file (and the viewer, for at most a few seconds).
    pub fn finish(&self) {
        if let Err(e) = self.rec.flush_with_timeout(Duration::from_secs(10)) {
            eprintln!(
                "rerun: flushing the stream failed ({e}); {} is complete",
                self.path.display()
            );
        }
    }
}

impl Drop for RerunSink {
    fn drop(&mut self) {
        self.finish();
    }
}

impl EventSink for RerunSink {
    fn emit(&mut self, event: &Event) {
        if let Err(e) = self.write(event) {
            eprintln!("rerun: logging failed ({e}); training goes on");
        }
    }
}

/// `v` rotated by the unit quaternion `q = [w, x, y, z]`.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let u = [x, y, z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let c = cross(u, t);
    [v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2]]
}

/// One geom as a static shape in its body's frame.
fn log_geom(rec: &RecordingStream, entity: &str, g: &GeomShape) -> Result<()> {
    let f = |v: [f64; 3]| v.map(|x| x as f32);
    let colour = rerun::Color::from_unmultiplied_rgba(
        (g.rgba[0] * 255.0) as u8,
        (g.rgba[1] * 255.0) as u8,
        (g.rgba[2] * 255.0) as u8,
        255,
    );
    let quat = rerun::Quaternion::from_wxyz(g.quat.map(|v| v as f32));
    match g.kind {
        GeomKind::Plane => {
            // A patch of the (often 40 m) floor, so that the viewer's camera frames the robot.
            let hx = if g.size[0] > 0.0 { g.size[0].min(4.0) } else { 4.0 };
            let hy = if g.size[1] > 0.0 { g.size[1].min(4.0) } else { 4.0 };
            rec.log_static(
                entity,
                &rerun::Boxes3D::from_centers_and_half_sizes([f(g.pos)], [[hx as f32, hy as f32, 0.001]])
                    .with_quaternions([quat])
                    .with_colors([rerun::Color::from_rgb(200, 200, 210)])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        GeomKind::Box | GeomKind::Other => {
            rec.log_static(
                entity,
                &rerun::Boxes3D::from_centers_and_half_sizes([f(g.pos)], [f(g.size)])
                    .with_quaternions([quat])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        GeomKind::Sphere | GeomKind::Ellipsoid => {
            let half = if g.kind == GeomKind::Sphere {
                [g.size[0]; 3]
            } else {
                g.size
            };
            rec.log_static(
                entity,
                &rerun::Ellipsoids3D::from_centers_and_half_sizes([f(g.pos)], [f(half)])
                    .with_quaternions([quat])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        GeomKind::Capsule => {
            // Rerun's capsule runs from its origin along +z; MuJoCo's is centred on `pos`.
            let half = g.size[1];
            let offset = rotate(g.quat, [0.0, 0.0, -half]);
            let base = [g.pos[0] + offset[0], g.pos[1] + offset[1], g.pos[2] + offset[2]];
            rec.log_static(
                entity,
                &rerun::Capsules3D::from_lengths_and_radii([(2.0 * half) as f32], [g.size[0] as f32])
                    .with_translations([f(base)])
                    .with_quaternions([quat])
                    .with_colors([colour]),
            )?;
        }
        GeomKind::Cylinder => {
            rec.log_static(
                entity,
                &rerun::Cylinders3D::from_lengths_and_radii([(2.0 * g.size[1]) as f32], [g.size[0] as f32])
                    .with_centers([f(g.pos)])
                    .with_quaternions([quat])
                    .with_colors([colour])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
    }
    Ok(())
}

/// Time series for training, evaluation and bias, the 3-D rollout, opening on `env_step`.
fn blueprint() -> Blueprint {
    Blueprint::new(Grid::new([
        TimeSeriesView::new("evaluation").with_origin("/eval").into(),
        Spatial3DView::new("rollout").with_origin("/rollout").into(),
        TimeSeriesView::new("episodes")
            .with_origin("/train")
            .with_contents(["/train/episode_return", "/train/episode_length"])
            .into(),
        TimeSeriesView::new("losses")
            .with_origin("/train")
            .with_contents(["/train/critic_loss", "/train/actor_loss", "/train/alpha_loss"])
            .into(),
        TimeSeriesView::new("critic and policy")
            .with_origin("/train")
            .with_contents(["/train/q_mean", "/train/entropy", "/train/alpha", "/train/steps_per_s"])
            .into(),
        TimeSeriesView::new("bias").with_origin("/bias").into(),
    ]))
    .with_time_panel(TimePanel::new().with_timeline("env_step"))
}

/// Fails when `mode` needs something impossible before training starts.
pub fn check_mode(mode: &RerunMode) -> Result<()> {
    if let RerunMode::Connect(url) = mode
        && ProxyUri::from_str(url).is_err()
    {
        bail!("invalid Rerun URL '{url}': expected rerun+http://HOST:PORT/proxy");
    }
    Ok(())
}
