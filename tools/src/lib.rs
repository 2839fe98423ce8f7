//! The virtual cell: simulated hardware that `pegctl` talks to over the same sockets as the
//! real cell: the virtual FANUC (Stream Motion on UDP), the virtual Mini45 (CAN), the
//! virtual HDD, the peg-hole physics, and the cell that wires them together.

pub mod cell;
pub mod demo;
pub mod demonstrator;
pub mod hdd;
pub mod mini45;
pub mod physics;
pub mod teach;
pub mod trials;
pub mod virtual_fanuc;

/// `f(0) … f(count − 1)` on `jobs` threads, each taking the next index when it is free
/// (the simulations differ in length), in index order; `Err` if a worker panicked, so
/// a result is never silently missing.
pub fn parallel_map<T: Send>(
    count: usize,
    jobs: usize,
    f: impl Fn(usize) -> T + Sync,
) -> Result<Vec<T>, String> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done: Vec<std::thread::Result<Vec<(usize, T)>>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..jobs.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if k >= count {
                            break done;
                        }
                        done.push((k, f(k)));
                    }
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join()).collect()
    });
    let mut all = Vec::with_capacity(count);
    for worker in done {
        all.extend(worker.map_err(|_| "a worker thread panicked".to_string())?);
    }
    all.sort_by_key(|(k, _)| *k);
    Ok(all.into_iter().map(|(_, t)| t).collect())
}
