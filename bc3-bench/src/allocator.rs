//! The process's allocator: mimalloc, told to keep the pages of freed blocks.
//!
//! With glibc malloc the multi-MB tensors of an update are mmap-ed and unmapped on every
//! allocation, and the page faults cost the stacked ensemble ~20% of its update time; mimalloc
//! reuses them. By default, though, mimalloc 3.3 gives the pages of freed blocks back to the OS
//! ("purges" them) a while after they are freed (1 s, `options.c`), and later tensors then
//! fault fresh memory in again, as 2 MiB transparent huge pages that the kernel zeroes.
//! Measured with `bench update` (Hopper, 1 thread): identical processes took 2 000 to 30 000
//! page faults, and `clear_page` took up to 19% of a SAC update in one of them; with purging
//! off, every process took ~5 000 and BC3 ran ~2% faster (median of 4 interleaved rounds,
//! docs/bench/mimalloc-purge-2026-12-15.txt). Training's memory peaks early (the replay buffer
//! is allocated at once), so nothing grows from keeping what was freed.

use std::os::raw::{c_int, c_long};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc 3's `mi_option_purge_delay` (`mimalloc.h`: "memory purging is delayed by N milli
/// seconds; ... -1 for no purging at all"). libmimalloc-sys 0.1.49 binds the function but not
/// this constant; the test checks the library's major version and the option's default.
const MI_OPTION_PURGE_DELAY: c_int = 15;

/// Keeps freed memory mapped for reuse (see the module's doc); call first thing in `main`.
pub fn keep_freed_memory() {
    // SAFETY: sets a plain integer option of the allocator; any value is valid, and mimalloc
    // reads its options at each purge, so a change at run time takes effect from then on.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1 as c_long) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn purging_is_off_in_the_mimalloc_major_version_the_option_number_belongs_to() {
        // SAFETY: reads the library's version number.
        let version = unsafe { libmimalloc_sys::mi_version() };
        assert_eq!(
            version / 10000,
            3,
            "mimalloc {version}: MI_OPTION_PURGE_DELAY (15) is mimalloc 3's numbering; check mimalloc.h"
        );
        // SAFETY: reads an integer option.
        let before = unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) };
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
            assert_eq!(
                before, 1000,
                "mimalloc 3.3's default purge delay (1000 ms) under option 15"
            );
        }
        keep_freed_memory();
        // SAFETY: as above.
        assert_eq!(unsafe { libmimalloc_sys::mi_option_get(MI_OPTION_PURGE_DELAY) }, -1);
    }
}
