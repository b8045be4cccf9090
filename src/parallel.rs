//! Independent per-frame work (decoding, priors) spread over the CPU's cores, with the results
//! and the first error in index order, as a serial loop would give them.

/// `f(0..n)` on up to `available_parallelism` worker threads, results in index order (frames'
/// decoding and priors are independent and each is deterministic, so the outputs and the first
/// error in frame order are those of a serial loop). Workers take the next index from a shared
/// counter, so a slow frame does not hold up a whole share.
pub(crate) fn parallel_map<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let workers = std::thread::available_parallelism().map_or(1, |v| v.get()).min(n);
    if workers <= 1 {
        return (0..n).map(f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut slots: Vec<Option<T>> = std::iter::repeat_with(|| None).take(n).collect();
    let done: Vec<Vec<(usize, T)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if k >= n {
                            break mine;
                        }
                        mine.push((k, f(k)));
                    }
                })
            })
            .collect();
        // a worker's panic is a bug: re-raise it on this thread rather than lose a frame
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    for (k, v) in done.into_iter().flatten() {
        slots[k] = Some(v);
    }
    slots
        .into_iter()
        .map(|v| v.expect("every index was taken by one worker"))
        .collect()
}
