//! Training images without end: an [`ImageSource`] draws image `i` of a seeded stream (a
//! simulator, a procedural generator), and [`Prefetch`] renders a range of them on a
//! background thread while the training step runs.
//!
//! Determinism: image `i` must be a function of the source's settings and `i` alone, and
//! [`Prefetch`] hands them out in index order through a bounded channel, so a fixed seed gives a
//! fixed stream whatever the timing of the two threads (and a resumed run, which restarts the
//! stream at its epoch's first index, sees what an uninterrupted one saw).
//!
//! This crate knows no simulator: `vservo-run`, where the simulator and the detector meet,
//! implements the trait for the simulated cell (`vservo_run::detector_data`).
//!
//! Boxes are continuous pixel corners `[x0, y0, x1, y1]` (VOC's `[xmin − 1, ymin − 1, xmax,
//! ymax]`, [`crate::voc::from_devkit`]), images RGB bytes, row-major.

use std::ops::Range;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;

use crate::error::{Error, Result};

/// One labelled box of a [`LabelledImage`].
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledBox {
    /// Class name (one of the source's [`classes`](ImageSource::classes)).
    pub class: String,
    /// `[x0, y0, x1, y1]`, continuous pixel corners.
    pub bbox: [f64; 4],
}

/// One training image and its boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledImage {
    /// RGB bytes, `width × height × 3`, row-major.
    pub rgb: Vec<u8>,
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// The labelled objects.
    pub objects: Vec<LabelledBox>,
}

/// A seeded, endless stream of labelled images.
pub trait ImageSource: Send + Sync {
    /// The label set, in the order a model trained on it numbers its classes.
    fn classes(&self) -> Vec<String>;
    /// Image `index` of the stream: the same index gives the same image, bit for bit.
    ///
    /// # Errors
    /// The source's own (a scene that fails to build, a render error).
    fn image(&self, index: u64) -> Result<LabelledImage>;
    /// The settings that fix the stream, recorded in a checkpoint so that a resume with other
    /// settings is refused.
    fn describe(&self) -> serde_json::Value;
}

/// Images `range` of a source, rendered in order on a background thread, at most `ahead`
/// images ahead of the consumer. Dropping it stops the thread (after the image in progress).
pub struct Prefetch {
    rx: Option<Receiver<Result<LabelledImage>>>,
    thread: Option<JoinHandle<()>>,
    left: u64,
}

impl Prefetch {
    /// Starts rendering `range` of `source` (`ahead` ≥ 1 images buffered).
    ///
    /// # Errors
    /// [`Error::Invalid`] if the thread cannot be spawned.
    pub fn start(source: Arc<dyn ImageSource>, range: Range<u64>, ahead: usize) -> Result<Self> {
        let (tx, rx) = sync_channel(ahead.max(1));
        let left = range.end.saturating_sub(range.start);
        let thread = std::thread::Builder::new()
            .name("vservo-prefetch".into())
            .spawn(move || {
                for i in range {
                    // a closed channel: the consumer is gone, stop
                    if tx.send(source.image(i)).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| Error::Invalid {
                what: "the image prefetch thread".into(),
                value: e.to_string(),
                expected: "a thread the system can start".into(),
            })?;
        Ok(Self {
            rx: Some(rx),
            thread: Some(thread),
            left,
        })
    }

    /// Images not handed out yet.
    #[must_use]
    pub fn remaining(&self) -> u64 {
        self.left
    }
}

impl Iterator for Prefetch {
    type Item = Result<LabelledImage>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        match self.rx.as_ref()?.recv() {
            Ok(image) => Some(image),
            // the thread ended early: it panicked inside the source
            Err(_) => Some(Err(Error::Invalid {
                what: "the image prefetch thread".into(),
                value: "ended before its last image".into(),
                expected: "a source that returns an error instead of panicking".into(),
            })),
        }
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // closing the channel first makes a blocked send fail, so the join returns
        drop(self.rx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// A source whose image `i` is a pattern of `i` and a seed; it counts its renders and fails
    /// at `fail_at`.
    struct Pattern {
        seed: u64,
        rendered: AtomicU64,
        fail_at: u64,
    }

    impl ImageSource for Pattern {
        fn classes(&self) -> Vec<String> {
            vec!["box".into()]
        }
        fn image(&self, index: u64) -> Result<LabelledImage> {
            self.rendered.fetch_add(1, Ordering::SeqCst);
            if index == self.fail_at {
                return Err(Error::Invalid {
                    what: format!("image {index}"),
                    value: "broken".into(),
                    expected: "a test source".into(),
                });
            }
            let v = (index.wrapping_mul(31) ^ self.seed) as u8;
            Ok(LabelledImage {
                rgb: vec![v; 4 * 3 * 3],
                width: 4,
                height: 3,
                objects: vec![LabelledBox {
                    class: "box".into(),
                    bbox: [0.0, 0.0, index as f64, 1.0],
                }],
            })
        }
        fn describe(&self) -> serde_json::Value {
            serde_json::json!({"seed": self.seed})
        }
    }

    fn pattern(seed: u64, fail_at: u64) -> Arc<Pattern> {
        Arc::new(Pattern {
            seed,
            rendered: AtomicU64::new(0),
            fail_at,
        })
    }

    #[test]
    fn the_prefetched_stream_is_the_sources_images_in_order() {
        let src = pattern(7, u64::MAX);
        for ahead in [1, 3, 64] {
            let got: Vec<_> = Prefetch::start(src.clone(), 5..25, ahead)
                .unwrap()
                .map(Result::unwrap)
                .collect();
            let want: Vec<_> = (5..25).map(|i| src.image(i).unwrap()).collect();
            assert_eq!(got, want, "ahead {ahead}");
        }
        // another seed, another stream
        let other: Vec<_> = Prefetch::start(pattern(8, u64::MAX), 5..25, 4)
            .unwrap()
            .map(Result::unwrap)
            .collect();
        assert_ne!(other[0].rgb, src.image(5).unwrap().rgb);
    }

    #[test]
    fn an_error_is_handed_on_in_its_place_and_a_drop_stops_the_thread() {
        let src = pattern(1, 3);
        let got: Vec<_> = Prefetch::start(src.clone(), 0..6, 2).unwrap().collect();
        assert_eq!(got.len(), 6);
        assert!(got[3].is_err() && got.iter().filter(|r| r.is_err()).count() == 1);
        // a consumer that stops early: the thread renders at most `ahead` + 2 more, then ends
        let src = pattern(1, u64::MAX);
        let mut p = Prefetch::start(src.clone(), 0..1_000_000, 2).unwrap();
        p.next().unwrap().unwrap();
        assert_eq!(p.remaining(), 999_999);
        drop(p);
        let n = src.rendered.load(Ordering::SeqCst);
        assert!(n <= 5, "{n} images rendered for one consumed");
        assert_eq!(Prefetch::start(src, 4..4, 2).unwrap().count(), 0);
    }
}
