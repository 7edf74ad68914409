"""`model.logger`: Stable-Baselines3's `Logger` interface (`record`, `record_mean`, `dump`), so
that a callback's `self.logger.record("custom/x", v)` works as under SB3.

`dump(step)` prints SB3's console table when the model's `verbose >= 1` and writes the numeric
values to the model's TensorBoard run when `tensorboard_log` is set, except keys recorded with
`exclude` naming the format ("stdout" or "log" for the table, "tensorboard"), as SB3's
`Logger` does; then it forgets
them. Values recorded with `record_mean` are averaged over their calls since the last dump.
"""

import numbers


class Logger:
    """What SB3's callbacks and users call on `model.logger`."""

    def __init__(self, *, stdout=False, tensorboard=None, table=None, folder=None):
        self.name_to_value = {}
        self.name_to_count = {}
        self.name_to_excluded = {}
        self.level = 20  # SB3's INFO
        self._stdout, self._tensorboard, self._table, self._folder = stdout, tensorboard, table, folder

    def record(self, key, value, exclude=None):
        """Keeps `value` under `key` until the next `dump` (the last call wins)."""
        self.name_to_value[key] = value
        self.name_to_excluded[key] = _formats(exclude)

    def record_mean(self, key, value, exclude=None):
        """Keeps the running mean of `value` under `key` until the next `dump`."""
        if value is None:
            return
        old, count = self.name_to_value.get(key, 0.0), self.name_to_count.get(key, 0)
        self.name_to_value[key] = old * count / (count + 1) + value / (count + 1)
        self.name_to_count[key] = count + 1
        self.name_to_excluded[key] = _formats(exclude)

    def dump(self, step=0):
        """Writes the values kept since the last dump (the table, TensorBoard), then forgets them."""
        if self._stdout and self._table is not None:
            shown = {k: v for k, v in self.name_to_value.items()
                     if not {"stdout", "log"} & set(self.name_to_excluded[k])}
            if shown:
                print(self._table(shown))
        if self._tensorboard is not None:
            scalars = {k: float(v) for k, v in self.name_to_value.items()
                       if "tensorboard" not in self.name_to_excluded[k]
                       and isinstance(v, numbers.Real) and not isinstance(v, bool)}
            if scalars:
                self._tensorboard.add_scalars(scalars, step)
        self.name_to_value.clear()
        self.name_to_count.clear()
        self.name_to_excluded.clear()

    def get_dir(self):
        """The TensorBoard run directory, else None (SB3: the log folder)."""
        return self._folder

    def set_level(self, level):
        """Sets `level` (kept for SB3's API; bc3's logger has no levels below its table)."""
        self.level = level

    def close(self):
        """Nothing to close: the TensorBoard writer belongs to `learn`."""


def _formats(exclude):
    """`exclude` as a tuple of format names."""
    if exclude is None:
        return ()
    return (exclude,) if isinstance(exclude, str) else tuple(exclude)
