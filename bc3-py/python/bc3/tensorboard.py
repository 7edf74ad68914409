"""TensorBoard logs in Stable-Baselines3's layout, for `bc3.SAC(..., tensorboard_log=DIR)`.

bc3's trainer writes the run directory's `episodes.csv` and `metrics.csv` from Rust, on a
worker thread that runs without the GIL. `TensorBoardLog` tails those two files from a Python
thread while `learn` runs and writes what SB3's logger writes to TensorBoard, under SB3's tags
and at SB3's steps (`num_timesteps`):

- every `log_interval` training episodes (SB3's `_dump_logs`, called from `collect_rollouts`):
  `rollout/ep_rew_mean`, `rollout/ep_len_mean` (the means over the last `stats_window_size`
  episodes), `time/fps`, and the `train/` values of the last update logged by then
  (`train/actor_loss`, `train/critic_loss`, `train/learning_rate`, and for SAC and BC3
  `train/ent_coef`, with `train/ent_coef_loss` when the coefficient is learned);
- never: `time/episodes`, `time/time_elapsed`, `time/total_timesteps` and `train/n_updates`,
  which SB3 records with `exclude="tensorboard"` (its console table shows them, its
  TensorBoard logs do not).

Runs go where SB3's `configure_logger` puts them: `<tensorboard_log>/<tb_log_name>_<N>`, N one
past the largest there, or the largest itself when `learn(reset_num_timesteps=False)`
continues.
"""

import csv
import pathlib
import threading
import time
import warnings
from collections import deque

#: Seconds between two reads of the run files while `learn` runs.
POLL_SECONDS = 0.5


def summary_writer_class():
    """tensorboardX's `SummaryWriter`, else torch.utils.tensorboard's; ImportError naming the
    fix when neither imports."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ImportError("tensorboard_log needs a TensorBoard writer and none is installed: "
                              "pip install tensorboardX (or install torch and tensorboard)") from None
    return SummaryWriter


def latest_run_id(log_path, log_name):
    """The largest N of the `<log_name>_<N>` entries in `log_path`, 0 if none (SB3's
    `get_latest_run_id`)."""
    path = pathlib.Path(log_path)
    if not path.is_dir():
        return 0
    ids = [0]
    for entry in path.iterdir():
        name, _, number = entry.name.rpartition("_")
        if name == log_name and number.isdigit():
            ids.append(int(number))
    return max(ids)


def run_log_dir(tensorboard_log, tb_log_name, reset_num_timesteps):
    """The directory a `learn` logs to (SB3's `configure_logger`): a new `<tb_log_name>_<N>`,
    or with `reset_num_timesteps=False` the latest one, which it continues."""
    latest = latest_run_id(tensorboard_log, tb_log_name)
    number = latest + 1 if reset_num_timesteps else latest
    return pathlib.Path(tensorboard_log) / f"{tb_log_name}_{number}"


def rollout_values(episodes):
    """SB3's `rollout/` means over `episodes` (episodes.csv rows; the window already cut),
    nothing when there are none."""
    if not episodes:
        return {}
    count = len(episodes)
    return {"rollout/ep_rew_mean": sum(float(e["return"]) for e in episodes) / count,
            "rollout/ep_len_mean": sum(float(e["length"]) for e in episodes) / count}


class _CsvTail:
    """The rows a writer appends to a CSV file, read a few at a time: each `read` gives the
    complete lines added since the last one, as dicts (a line without its newline yet waits
    for the next read)."""

    def __init__(self, path, skip_existing=False):
        self.path = pathlib.Path(path)
        self._offset, self._header = 0, None
        if skip_existing and self.path.is_file():
            with open(self.path, "rb") as f:
                self._header = next(csv.reader([f.readline().decode()]), None)
                f.seek(0, 2)
                self._offset = f.tell()

    def read(self):
        """The rows completed since the last read ([] while the file does not exist)."""
        if not self.path.is_file():
            return []
        with open(self.path, "rb") as f:
            f.seek(self._offset)
            chunk = f.read()
        end = chunk.rfind(b"\n") + 1
        self._offset += end
        lines = chunk[:end].decode().splitlines()
        if self._header is None and lines:
            self._header = next(csv.reader(lines[:1]))
            lines = lines[1:]
        return [dict(zip(self._header, row)) for row in csv.reader(lines)]


class TensorBoardLog:
    """Writes one `learn`'s TensorBoard scalars from the run directory's CSV files, live: call
    `start()` before the trainer runs and `stop()` when it returns (or use it as a context
    manager); `stop` reads what is left (the trainer flushes its files when it stops, error or
    not), writes it and closes the event file.

    `base`: the run's step where SB3's `num_timesteps` is 0 (episodes after it count, as SB3's
    episode buffer and counter do since the last `reset_num_timesteps=True`); `start`: the
    run's step when this `learn` began (only episodes after it are logged; `time/fps` counts
    from it); `train_values`: a function of a metrics.csv row giving the `train/` values
    (called on this thread, so it must not touch the learner that `learn` holds)."""

    def __init__(self, run_dir, log_dir, *, base, start, log_interval, window, train_values,
                 writer_class=None):
        run_dir = pathlib.Path(run_dir)
        self.log_dir = pathlib.Path(log_dir)
        self._writer_class = writer_class or summary_writer_class()
        self._episodes_file = _CsvTail(run_dir / "episodes.csv")
        # Updates before this learn are not needed: its first logged update comes within 10.
        self._metrics_file = _CsvTail(run_dir / "metrics.csv", skip_existing=True)
        self._base, self._start, self._log_interval = base, start, log_interval
        self._train_values = train_values
        self._window = deque(maxlen=window)
        self._counted = 0                # episodes since `base` (SB3's `_episode_num`)
        self._waiting = deque()          # episodes read, not yet counted
        self._updates = deque()          # metrics rows read, not yet reached
        self._update = None              # the last metrics row at or before the episode counted
        self._latest_step = start        # the largest step in any row read
        self._latest_update_step = -1    # the largest step in metrics.csv read
        self._writer = self._thread = self._began = self._error = None
        self._stopping = threading.Event()
        self._writing = threading.Lock()  # the tailing thread and a callback's logger both write

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, exc_type, exc, tb):
        try:
            self.stop()
        except Exception as e:
            if exc_type is None:
                raise
            # learn's own error is the one to see; the log's comes as a warning
            warnings.warn(f"bc3: the TensorBoard log in {self.log_dir} is incomplete: {e}",
                          RuntimeWarning, stacklevel=2)

    def start(self):
        """Opens the event file (SB3 opens its writer in `learn` too) and starts tailing."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        # A name that sorts after this directory's earlier files: tensorboardX names files
        # by the second, and a second writer in the same second would overwrite the first's.
        self._writer = self._writer_class(str(self.log_dir), filename_suffix=f".{time.time_ns()}")
        self._began = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="bc3-tensorboard", daemon=True)
        self._thread.start()

    def stop(self):
        """Stops tailing, writes every row left and closes the event file; raises the error
        that stopped the tailing thread, if one did."""
        if self._thread is None:
            return
        self._stopping.set()
        self._thread.join()
        self._thread = None
        try:
            if self._error is None:
                self._poll(final=True)
        finally:
            self._writer.close()
        if self._error is not None:
            raise self._error

    def _run(self):
        """The tailing thread: a read every POLL_SECONDS until `stop`."""
        try:
            while not self._stopping.wait(POLL_SECONDS):
                self._poll(final=False)
        except Exception as e:  # noqa: BLE001 - kept for stop() to raise on the caller's thread
            self._error = e

    def _poll(self, final):
        """Reads the rows added since the last poll and writes the dumps they complete. An
        episode is counted once metrics.csv has reached its step (the trainer buffers the two
        files apart), so that its `train/` values are those of the last update logged by
        then; the final poll counts every episode left."""
        self._read()
        fps = int((self._latest_step - self._start) / max(time.monotonic() - self._began, 1e-9))
        wrote = False
        while self._waiting:
            step = int(self._waiting[0]["step"])
            if step > self._start and not final and self._latest_update_step < step:
                break
            while self._updates and int(self._updates[0]["step"]) <= step:
                self._update = self._updates.popleft()
            self._count(self._waiting.popleft())
            if step > self._start and self._log_interval and self._counted % self._log_interval == 0:
                self._dump(step - self._base, fps)
                wrote = True
        if wrote:
            self._writer.flush()

    def _read(self):
        """Takes the new rows of both files."""
        updates = self._metrics_file.read()
        episodes = [e for e in self._episodes_file.read() if int(e["step"]) > self._base]
        self._updates.extend(updates)
        self._waiting.extend(episodes)
        steps = [int(row["step"]) for row in updates + episodes]
        if updates:
            self._latest_update_step = max(self._latest_update_step, int(updates[-1]["step"]))
        self._latest_step = max([self._latest_step, *steps])

    def _count(self, episode):
        """Counts a finished episode, as SB3's `_update_info_buffer` and `_episode_num`."""
        self._window.append(episode)
        self._counted += 1

    def _dump(self, num_timesteps, fps):
        """Writes SB3's TensorBoard scalars at `num_timesteps` (its `logger.dump(step=...)`).
        `fps` is the steps per second since this learn began, as read now: the trainer
        writes its rows in bursts, so the dumps of one burst share it."""
        values = {"time/fps": fps, **rollout_values(list(self._window))}  # not SB3's excluded ones
        if self._update is not None:
            values.update(self._train_values(self._update))
        self.add_scalars(values, num_timesteps)

    def add_scalars(self, values, num_timesteps):
        """Writes `values` (tag -> number) at `num_timesteps` (SB3's steps), from either thread
        (the tailing one, or a callback's `logger.dump` on the thread that called `learn`)."""
        with self._writing:
            for key in sorted(values):
                self._writer.add_scalar(key, values[key], num_timesteps)
