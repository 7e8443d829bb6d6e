//! The background fetch thread of [`crate::lod::LodMesh::refine_streaming`]:
//! it takes pages from a wish list that the refiner replaces on every step
//! (most important first, so a moving camera's stale wishes are dropped),
//! reads runs of adjacent wished pages in one request, decodes them, and
//! hands them back through a channel. A page that fails to read or decode
//! comes back as a failure with its message, alone (a run that fails is
//! retried page by page); it is not asked for again.
//!
//! Invariant: a page is in at most one of wished, in flight, delivered
//! (sent back: in the channel, or with the refiner); a delivered page is
//! never wished again.

use std::collections::{HashMap, HashSet};
use std::sync::mpsc::{channel, Receiver, TryRecvError};
use std::sync::{Arc, Condvar, Mutex};

use jnd_storage::jpm::JpmReader;

use crate::lod::{fetch_pages, Page};
use crate::source::Source;

/// At most this many adjacent pages go in one request.
const RUN_PAGES: usize = 8;

pub(crate) enum Arrival {
    Page(usize, Page),
    Failed(usize, String),
}

#[derive(Default)]
struct Wishes {
    pages: Vec<usize>,
    in_flight: Vec<usize>,
    delivered: HashSet<usize>,
    stop: bool,
}

pub(crate) struct Fetcher {
    wishes: Arc<(Mutex<Wishes>, Condvar)>,
    arrivals: Receiver<Arrival>,
}

impl Fetcher {
    /// Start the thread over `source`, with the file's prefix (header,
    /// index, base mesh) and what the first read brought after it.
    pub(crate) fn start(source: Arc<dyn Source>, prefix: Arc<Vec<u8>>, head: Arc<Vec<u8>>) -> Fetcher {
        let wishes: Arc<(Mutex<Wishes>, Condvar)> = Arc::default();
        let (send, arrivals) = channel();
        let shared = wishes.clone();
        std::thread::Builder::new()
            .name("jnd-client-fetch".into())
            .spawn(move || {
                let r = JpmReader::new(&prefix).expect("checked when opened");
                loop {
                    let run = {
                        let (lock, wake) = &*shared;
                        let mut w = lock.lock().unwrap_or_else(|e| e.into_inner());
                        while w.pages.is_empty() && !w.stop {
                            w = wake.wait(w).unwrap_or_else(|e| e.into_inner());
                        }
                        if w.stop {
                            return;
                        }
                        // The first wish and the wished pages adjacent to it.
                        let first = w.pages[0];
                        let (mut lo, mut hi) = (first, first);
                        while lo > 0 && hi - lo + 1 < RUN_PAGES && w.pages.contains(&(lo - 1)) {
                            lo -= 1;
                        }
                        while hi + 1 < r.pages.len() && hi - lo + 1 < RUN_PAGES && w.pages.contains(&(hi + 1)) {
                            hi += 1;
                        }
                        w.pages.retain(|p| !(lo..=hi).contains(p));
                        w.in_flight = (lo..=hi).collect();
                        w.in_flight.clone()
                    };
                    let mut got = HashMap::new();
                    let mut failed = Vec::new();
                    if fetch_pages(&r, &*source, &head, &mut got, &run).is_err() {
                        for &p in &run {
                            if let Err(e) = fetch_pages(&r, &*source, &head, &mut got, &[p]) {
                                failed.push((p, e.to_string()));
                            }
                        }
                    }
                    // Sent before they leave the in-flight list for the
                    // delivered set, so none is ever wished again.
                    let mut out: Vec<Arrival> = got.into_iter().map(|(p, page)| Arrival::Page(p, page)).collect();
                    out.extend(failed.into_iter().map(|(p, m)| Arrival::Failed(p, m)));
                    for a in out {
                        if send.send(a).is_err() {
                            return;
                        }
                    }
                    let mut w = shared.0.lock().unwrap_or_else(|e| e.into_inner());
                    let done = std::mem::take(&mut w.in_flight);
                    w.delivered.extend(done);
                }
            })
            .expect("spawning the fetch thread");
        Fetcher { wishes, arrivals }
    }

    /// Replace the wish list (most important first); pages in flight or
    /// delivered are left out of it.
    pub(crate) fn wish(&self, pages: Vec<usize>) {
        let (lock, wake) = &*self.wishes;
        let mut w = lock.lock().unwrap_or_else(|e| e.into_inner());
        let list: Vec<usize> = pages.into_iter().filter(|p| !w.in_flight.contains(p) && !w.delivered.contains(p)).collect();
        w.pages = list;
        wake.notify_one();
    }

    /// What has arrived since the last call, without waiting.
    pub(crate) fn arrived(&self) -> Vec<Arrival> {
        let mut out = Vec::new();
        loop {
            match self.arrivals.try_recv() {
                Ok(a) => out.push(a),
                Err(TryRecvError::Empty) | Err(TryRecvError::Disconnected) => return out,
            }
        }
    }
}

impl Drop for Fetcher {
    /// The thread ends after the request it is in (not waited for).
    fn drop(&mut self) {
        let (lock, wake) = &*self.wishes;
        lock.lock().unwrap_or_else(|e| e.into_inner()).stop = true;
        wake.notify_one();
    }
}
