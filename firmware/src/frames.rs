//! Where the send loop's poses come from: the pipeline on the send thread
//! (`--workers 1`), or `--workers N` inference threads on alternating frames whose
//! results are handed out in the order the frames were taken.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use f2m_runtime::handoff::{self, FrameInfo};
use f2m_runtime::pipeline::Pose;

use crate::STOP;

/// What the send loop gets next: a frame's result, nothing yet, or the end.
pub enum Next {
    /// A frame's info and its pose or error, in the order the frames were taken.
    Frame(FrameInfo, Result<f2m_runtime::link::LinkPose, f2m_runtime::pipeline::PipelineError>),
    Idle,
    Closed,
}

/// Where the send loop's poses come from: inference on this thread (`workers = 1`), or
/// `workers` inference threads, each with its own fork of the pipeline (the same graph,
/// its own state), taking the newest frame from the handoff when free and copying it out
/// into its own buffer (allocated once), so capture never waits and latency stays one
/// inference plus at most one frame.
pub enum Frames {
    Inline {
        consumer: handoff::Consumer,
        pipeline: f2m_runtime::pipeline::Pipeline,
        pose: Pose,
        slow_ms: Option<u64>,
    },
    Workers {
        /// The handoff's consumer and how many frames were taken from it.
        consumer: Arc<std::sync::Mutex<(handoff::Consumer, u64)>>,
        results: std::sync::mpsc::Receiver<(FrameInfo, u64, Result<f2m_runtime::link::LinkPose, f2m_runtime::pipeline::PipelineError>)>,
        threads: Vec<std::thread::JoinHandle<()>>,
        /// Results that came before an earlier-taken frame's (at most one per worker;
        /// capacity reserved at start), and the order of the next one to hand out.
        pending: Vec<(FrameInfo, u64, Result<f2m_runtime::link::LinkPose, f2m_runtime::pipeline::PipelineError>)>,
        next_order: u64,
    },
}

impl Frames {
    pub fn workers(
        consumer: handoff::Consumer,
        pipeline: f2m_runtime::pipeline::Pipeline,
        workers: usize,
        capacity: usize,
        layout: f2m_runtime::frame::FrameLayout,
        slow_ms: Option<u64>,
    ) -> Result<Frames> {
        let consumer = Arc::new(std::sync::Mutex::new((consumer, 0u64)));
        // Bounded: a worker whose result is not yet sent waits (no queue grows).
        let (tx, results) = std::sync::mpsc::sync_channel(workers);
        let mut pipelines = Vec::with_capacity(workers);
        for _ in 1..workers {
            pipelines.push(pipeline.fork().context("starting an inference worker")?);
        }
        pipelines.push(pipeline);
        let mut threads = Vec::with_capacity(workers);
        for (i, mut p) in pipelines.into_iter().enumerate() {
            let (consumer, tx) = (consumer.clone(), tx.clone());
            let t = std::thread::Builder::new()
                .name(format!("infer-{i}"))
                .spawn(move || {
                    let mut buf = vec![0u8; capacity];
                    let mut pose = Pose::default();
                    while !STOP.load(Ordering::SeqCst) {
                        let (info, order, len) = {
                            let Ok(mut guard) = consumer.lock() else { break };
                            let (c, taken) = &mut *guard;
                            match c.take(Duration::from_millis(100)) {
                                Ok(Some(t)) => {
                                    let n = t.bytes.len().min(buf.len());
                                    buf[..n].copy_from_slice(&t.bytes[..n]);
                                    let order = *taken;
                                    *taken += 1;
                                    (t.info, order, n)
                                }
                                Ok(None) => continue,
                                Err(handoff::Closed) => break,
                            }
                        };
                        let res = p.process(&layout, &buf[..len], info.seq, info.ts_capture_ns, &mut pose);
                        if let Some(ms) = slow_ms {
                            std::thread::sleep(Duration::from_millis(ms));
                        }
                        let out = res.map(|()| p.link_packet(&pose));
                        if tx.send((info, order, out)).is_err() {
                            break;
                        }
                    }
                })
                .context("starting an inference thread")?;
            threads.push(t);
        }
        Ok(Frames::Workers { consumer, results, threads, pending: Vec::with_capacity(workers), next_order: 0 })
    }

    pub fn next(&mut self, layout: &f2m_runtime::frame::FrameLayout, timeout: Duration) -> Next {
        match self {
            Frames::Inline { consumer, pipeline, pose, slow_ms } => {
                let taken = match consumer.take(timeout) {
                    Ok(Some(t)) => t,
                    Ok(None) => return Next::Idle,
                    Err(handoff::Closed) => return Next::Closed,
                };
                let info = taken.info;
                let res = pipeline.process(layout, taken.bytes, info.seq, info.ts_capture_ns, pose);
                if let Some(ms) = *slow_ms {
                    std::thread::sleep(Duration::from_millis(ms));
                }
                Next::Frame(info, res.map(|()| pipeline.link_packet(pose)))
            }
            // Handed out in the order the frames were taken: a worker that finishes first
            // waits here for the one that took the earlier frame (every taken frame gives
            // a result, a pose or an error), so nothing is dropped for being late.
            Frames::Workers { results, pending, next_order, .. } => {
                let until = Instant::now() + timeout;
                loop {
                    if let Some(i) = pending.iter().position(|p| p.1 == *next_order) {
                        let (info, _, res) = pending.swap_remove(i);
                        *next_order += 1;
                        return Next::Frame(info, res);
                    }
                    match results.recv_timeout(until.saturating_duration_since(Instant::now())) {
                        Ok(r) if r.1 == *next_order => {
                            *next_order += 1;
                            return Next::Frame(r.0, r.2);
                        }
                        Ok(r) => pending.push(r),
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => return Next::Idle,
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return Next::Closed,
                    }
                }
            }
        }
    }

    pub fn stats(&self) -> handoff::MailboxStats {
        match self {
            Frames::Inline { consumer, .. } => consumer.stats(),
            Frames::Workers { consumer, .. } => match consumer.lock() {
                Ok(c) => c.0.stats(),
                Err(p) => p.into_inner().0.stats(),
            },
        }
    }

    /// Close the handoff (capture's publish then fails with `Closed`) and join the
    /// workers (each ends at its next take, or when its result cannot be sent).
    pub fn close(&mut self) {
        match self {
            Frames::Inline { consumer, .. } => consumer.close(),
            Frames::Workers { consumer, results, threads, .. } => {
                match consumer.lock() {
                    Ok(c) => c.0.close(),
                    Err(p) => p.into_inner().0.close(),
                }
                // Unblock workers waiting to send.
                while results.try_recv().is_ok() {}
                for t in threads.drain(..) {
                    while !t.is_finished() {
                        while results.try_recv().is_ok() {}
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    let _ = t.join();
                }
            }
        }
    }
}
