//! The three-stage pipeline of `depthc complete`: CPU readers ahead of the GPU stage on the
//! calling thread, then CPU writers. The GPU stage keeps two frames in flight: it starts frame
//! i (upload and submit) before it finishes frame i - 1 (wait and read back), so on a GPU the
//! upload of one frame and the readback of the previous overlap the compute.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Condvar, Mutex};

#[derive(Clone, Copy, Debug)]
pub struct PipelineConfig {
    /// Reader threads.
    pub readers: usize,
    /// At most this many frames are read ahead of the one the GPU stage works on.
    pub ahead: usize,
    /// Writer threads.
    pub writers: usize,
}

/// The GPU stage: `start` begins a frame's work without waiting for it, `finish` waits for a
/// started frame and gives it to the writers (`Ok`) or its final outcome (`Err`, a failed
/// frame). Frames are started and finished in job order, at most two started and not finished.
pub trait GpuStage<A, B, O> {
    /// A frame started and not yet finished.
    type Started;
    /// Begins `a` (e.g. uploads and submits it).
    fn start(&mut self, a: A) -> Self::Started;
    /// Waits for a started frame and reads it back.
    fn finish(&mut self, s: Self::Started) -> std::result::Result<B, O>;
}

/// Runs `jobs` through three stages: `read` on `readers` threads (at most `ahead` frames beyond
/// the one being computed), the GPU `stage` on the calling thread, in job order (frame i
/// started before frame i - 1 is finished), and `write` on `writers` threads. Every outcome —
/// from the stage or `write` — goes to `done` on the calling thread, as soon as it is known (so
/// not necessarily in job order).
pub fn pipeline<J, A, B, O, G>(
    jobs: Vec<J>,
    cfg: PipelineConfig,
    read: impl Fn(J) -> A + Sync,
    stage: &mut G,
    write: impl Fn(B) -> O + Sync,
    mut done: impl FnMut(O),
) where
    G: GpuStage<A, B, O>,
    J: Send,
    A: Send,
    B: Send,
    O: Send,
{
    let n = jobs.len();
    let ahead = cfg.ahead.max(1);
    let jobs: Vec<Mutex<Option<J>>> = jobs.into_iter().map(|j| Mutex::new(Some(j))).collect();
    let next = AtomicUsize::new(0);
    // The index the compute stage waits for; readers stay below `wanted + ahead`.
    let wanted = (Mutex::new(0usize), Condvar::new());
    let (read_tx, read_rx) = mpsc::sync_channel::<(usize, A)>(ahead);
    let (write_tx, write_rx) = mpsc::sync_channel::<B>(cfg.writers.max(1));
    let write_rx = Mutex::new(write_rx);
    let (out_tx, out_rx) = mpsc::channel::<O>();
    std::thread::scope(|s| {
        for _ in 0..cfg.readers.max(1).min(n.max(1)) {
            let (read_tx, jobs, next, wanted, read) =
                (read_tx.clone(), &jobs, &next, &wanted, &read);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                {
                    let mut w = wanted.0.lock().unwrap_or_else(|p| p.into_inner());
                    while i >= w.saturating_add(ahead) {
                        w = wanted.1.wait(w).unwrap_or_else(|p| p.into_inner());
                    }
                }
                let Some(job) = jobs[i].lock().unwrap_or_else(|p| p.into_inner()).take() else {
                    break;
                };
                if read_tx.send((i, read(job))).is_err() {
                    break;
                }
            });
        }
        drop(read_tx);
        for _ in 0..cfg.writers.max(1) {
            let (write_rx, out_tx, write) = (&write_rx, out_tx.clone(), &write);
            s.spawn(move || loop {
                let job = write_rx.lock().unwrap_or_else(|p| p.into_inner()).recv();
                match job {
                    Ok(b) => {
                        if out_tx.send(write(b)).is_err() {
                            break;
                        }
                    }
                    Err(_) => break,
                }
            });
        }
        drop(out_tx);
        let mut pending: BTreeMap<usize, A> = BTreeMap::new();
        let mut want = 0;
        let mut in_flight: Option<G::Started> = None;
        let finish = |stage: &mut G, s: G::Started, done: &mut dyn FnMut(O)| match stage.finish(s) {
            Ok(b) => write_tx.send(b).is_ok(),
            Err(o) => {
                done(o);
                true
            }
        };
        while want < n {
            let a = match pending.remove(&want) {
                Some(a) => a,
                None => match read_rx.recv() {
                    Ok((i, a)) => {
                        pending.insert(i, a);
                        continue;
                    }
                    // Every reader is gone (one panicked): the scope re-raises the panic.
                    Err(_) => break,
                },
            };
            want += 1;
            *wanted.0.lock().unwrap_or_else(|p| p.into_inner()) = want;
            wanted.1.notify_all();
            let started = stage.start(a);
            if let Some(previous) = in_flight.replace(started) {
                if !finish(stage, previous, &mut done) {
                    break;
                }
            }
            while let Ok(o) = out_rx.try_recv() {
                done(o);
            }
        }
        if let Some(last) = in_flight.take() {
            finish(stage, last, &mut done);
        }
        // Release readers still waiting for their turn (only when the loop stopped early).
        *wanted.0.lock().unwrap_or_else(|p| p.into_inner()) = usize::MAX;
        wanted.1.notify_all();
        drop(read_rx);
        drop(write_tx);
        for o in out_rx.iter() {
            done(o);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pipeline_keeps_order_and_reports_everything() {
        /// Records the order of starts and finishes.
        struct Stage {
            events: Vec<String>,
        }
        impl GpuStage<usize, usize, String> for Stage {
            type Started = usize;
            fn start(&mut self, a: usize) -> usize {
                self.events.push(format!("start {a}"));
                a
            }
            fn finish(&mut self, a: usize) -> Result<usize, String> {
                self.events.push(format!("finish {a}"));
                if a % 10 == 3 {
                    Err(format!("fail {a}"))
                } else {
                    Ok(a)
                }
            }
        }
        let jobs: Vec<usize> = (0..50).collect();
        let mut stage = Stage { events: Vec::new() };
        let mut outcomes = Vec::new();
        pipeline(
            jobs,
            PipelineConfig {
                readers: 3,
                ahead: 2,
                writers: 2,
            },
            |j| {
                std::thread::sleep(std::time::Duration::from_micros(
                    ((j * 7919) % 13) as u64 * 100,
                ));
                j
            },
            &mut stage,
            |b| format!("ok {b}"),
            |o| outcomes.push(o),
        );
        // Frame i starts before frame i - 1 finishes; both in job order.
        let mut want = vec!["start 0".to_string()];
        for i in 1..50 {
            want.push(format!("start {i}"));
            want.push(format!("finish {}", i - 1));
        }
        want.push("finish 49".into());
        assert_eq!(stage.events, want);
        assert_eq!(outcomes.len(), 50);
        assert_eq!(outcomes.iter().filter(|o| o.starts_with("fail")).count(), 5);
    }
}
