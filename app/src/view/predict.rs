//! Live prediction for `hpano view --weights W`: the model on one background thread, run on the frame on
//! screen (the latest request wins) by `pipeline::infer::infer_frame`, the code `hpano infer` runs. Native
//! only (the browser build has no `--weights`); the app asks and merges, this module paints nothing.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use anyhow::Context as _;
use humanoidpano::model::candle_core::Device;
use humanoidpano::model::weights::Weights;
use humanoidpano::model::{HumanoidPano, ModelConfig};
use pipeline::infer::{InferOptions, InferredFrame, infer_frame};
use pipeline::jobs::{JobError, JobStatus};
use pipeline::model_io::DepthOptions;
use pipeline::source::scans_before;
use recording::file::Recording;
use recording::frames::FrameIndex;
use recording::msgs::{BevMap, SdaTrace};
use recording::tf::TfBuffer;
use viewer_plugins::{FrameScore, ViewFrame};

use crate::train::{Accumulate, LogitAdjust};

/// The open recording as the model reads it: its transforms, and (for `--accumulate`) the file and frame
/// index the earlier scans come from.
#[derive(Debug)]
pub struct RecordingContext {
    pub tf: Arc<TfBuffer>,
    pub scans: Option<(Arc<Recording>, Arc<FrameIndex>)>,
}

/// The model `hpano view --weights` predicts with, loaded before the window opens.
pub struct LiveModel {
    /// The weights file, for the UI.
    pub weights_path: PathBuf,
    model: HumanoidPano,
    config: ModelConfig,
    /// Per-class logit offsets (`--logit-adjust`), if any.
    adjustment: Option<Vec<f32>>,
    /// `--trace-stride`: the traced query cells' row and column spacing.
    trace_stride: usize,
    /// `--accumulate`: how the depth is made.
    depth: DepthOptions,
}

impl std::fmt::Debug for LiveModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveModel")
            .field("weights_path", &self.weights_path)
            .field("config", &self.config.name)
            .field("trace_stride", &self.trace_stride)
            .finish_non_exhaustive()
    }
}

impl LiveModel {
    /// Loads `weights` as `hpano infer` does (the model config is the file's; `logit_adjust`,
    /// `trace_stride` and `accumulate` mean what they mean there).
    pub fn load(
        weights: &Path,
        logit_adjust: LogitAdjust,
        trace_stride: usize,
        accumulate: Accumulate,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(trace_stride > 0, "--trace-stride must be at least 1");
        let loaded = Weights::load(weights).with_context(|| format!("loading {}", weights.display()))?;
        let model = loaded.model().with_context(|| format!("building the model of {}", weights.display()))?;
        let adjustment = logit_adjust.offsets(&loaded)?;
        let depth = accumulate.options(Some(&loaded))?;
        Ok(Self {
            weights_path: weights.to_owned(),
            model,
            config: loaded.config,
            adjustment,
            trace_stride,
            depth,
        })
    }

    /// The accumulation window the model's depth is made with, seconds.
    pub fn accumulate_s(&self) -> f64 {
        self.depth.accumulate_s
    }

    /// `frame` with the model's prediction and SDA trace in place of the recorded ones; the earlier scans
    /// of `--accumulate` come from `context`'s recording.
    pub fn predict(&self, frame: &ViewFrame, context: &RecordingContext) -> pipeline::Result<ViewFrame> {
        let options =
            InferOptions { trace_stride: self.trace_stride, adjustment: self.adjustment.as_deref() };
        let earlier = match &context.scans {
            Some((recording, frames)) => {
                scans_before(recording, frames, frame.frame.index, self.depth.accumulate_s)
            }
            None => Vec::new(),
        };
        let InferredFrame { bev_pred, sda } = infer_frame(
            &frame.frame,
            &context.tf,
            &earlier,
            &self.model,
            &self.config,
            &options,
            &Device::Cpu,
        )?;
        Ok(with_prediction(frame, bev_pred, sda))
    }
}

/// `frame` with `bev_pred` and `sda` in place of the recorded ones (stamped with the panorama's header
/// stamp, as `hpano infer` writes them).
fn with_prediction(frame: &ViewFrame, bev_pred: BevMap, sda: SdaTrace) -> ViewFrame {
    let mut predicted = frame.clone();
    predicted.frame.bev_pred = Some(bev_pred);
    predicted.frame.bev_pred_offset_ns = Some(0);
    predicted.frame.sda = Some(sda);
    predicted.frame.sda_offset_ns = Some(0);
    predicted
}

/// A prediction the background thread finished.
#[derive(Debug)]
pub struct Prediction {
    pub index: usize,
    /// The frame asked for with `bev_pred` and `sda` filled in, or why the model could not run on it.
    pub frame: Result<Arc<ViewFrame>, pipeline::Error>,
}

/// One frame to predict, of the recording `generation`.
struct Request {
    generation: u64,
    index: usize,
    frame: Arc<ViewFrame>,
    context: Arc<RecordingContext>,
}

#[derive(Default)]
struct Queue {
    /// The next frame to predict: a newer request replaces it (frames the user left are not predicted).
    pending: Option<Request>,
    /// The frame being predicted (generation, index).
    running: Option<(u64, usize)>,
    /// The predictor went away: the thread ends.
    closed: bool,
}

type Shared = Arc<(Mutex<Queue>, Condvar)>;

fn lock(shared: &Shared) -> MutexGuard<'_, Queue> {
    shared.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The model on a thread of its own: [`Self::request`] a frame, [`Self::poll`] for what came back.
pub struct Predictor {
    shared: Shared,
    replies: Receiver<(u64, Prediction)>,
    /// The thread's outcome (set when it could not start or panicked).
    status: Arc<JobStatus<()>>,
    /// The open recording (bumped by [`Self::set_recording`]) and what the model reads of it.
    generation: u64,
    context: Option<Arc<RecordingContext>>,
}

impl std::fmt::Debug for Predictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Predictor").field("generation", &self.generation).finish_non_exhaustive()
    }
}

impl Predictor {
    /// Starts the thread predicting with `model`; `wake` is called after each prediction (the window
    /// repaints).
    pub fn start(model: Arc<LiveModel>, wake: impl Fn() + Send + 'static) -> Self {
        Self::start_with(move |frame, tf| model.predict(frame, tf), wake)
    }

    /// [`Self::start`] with `predict` in place of a model.
    fn start_with(
        predict: impl Fn(&ViewFrame, &RecordingContext) -> pipeline::Result<ViewFrame> + Send + 'static,
        wake: impl Fn() + Send + 'static,
    ) -> Self {
        let shared: Shared = Arc::default();
        let (replies_tx, replies) = channel();
        let status = JobStatus::new();
        let worker = shared.clone();
        pipeline::jobs::spawn("predicting frames", status.clone(), move |_| {
            run(&predict, &worker, &replies_tx, &wake);
            Ok(())
        });
        Self { shared, replies, status, generation: 0, context: None }
    }

    /// Predicts the frames of a newly opened recording from now on; requests and predictions of the
    /// previous one are dropped.
    pub fn set_recording(&mut self, context: Arc<RecordingContext>) {
        self.generation += 1;
        self.context = Some(context);
        lock(&self.shared).pending = None;
    }

    /// Asks for frame `index` (replacing any request not started yet; none when `index` is being predicted
    /// already); nothing before a recording is set.
    pub fn request(&self, index: usize, frame: Arc<ViewFrame>) {
        let Some(context) = self.context.clone() else { return };
        let mut queue = lock(&self.shared);
        if queue.running == Some((self.generation, index)) {
            queue.pending = None;
            return;
        }
        queue.pending = Some(Request { generation: self.generation, index, frame, context });
        self.shared.1.notify_all();
    }

    /// The next finished prediction of the open recording, if any.
    pub fn poll(&self) -> Option<Prediction> {
        loop {
            let (generation, prediction) = self.replies.try_recv().ok()?;
            if generation == self.generation {
                return Some(prediction);
            }
        }
    }

    /// The frame being predicted or waiting to be, of the open recording.
    pub fn busy(&self) -> Option<usize> {
        let queue = lock(&self.shared);
        let running = queue.running.filter(|(g, _)| *g == self.generation).map(|(_, index)| index);
        running.or(queue.pending.as_ref().map(|r| r.index))
    }

    /// Why the thread is not running (it could not start, or it panicked).
    pub fn failure(&self) -> Option<JobError> {
        self.status.snapshot().finished.and_then(Result::err)
    }
}

impl Drop for Predictor {
    fn drop(&mut self) {
        lock(&self.shared).closed = true;
        self.shared.1.notify_all();
    }
}

/// The thread: predicts the pending frame, posts it, waits for the next, until the predictor goes.
fn run(
    predict: &dyn Fn(&ViewFrame, &RecordingContext) -> pipeline::Result<ViewFrame>,
    shared: &Shared,
    replies: &Sender<(u64, Prediction)>,
    wake: &dyn Fn(),
) {
    loop {
        let request = {
            let mut queue = lock(shared);
            loop {
                if queue.closed {
                    return;
                }
                if let Some(request) = queue.pending.take() {
                    queue.running = Some((request.generation, request.index));
                    break request;
                }
                queue = shared.1.wait(queue).unwrap_or_else(|poisoned| poisoned.into_inner());
            }
        };
        let Request { generation, index, frame, context } = request;
        let frame = predict(&frame, &context).map(Arc::new);
        let sent = replies.send((generation, Prediction { index, frame }));
        lock(shared).running = None;
        if sent.is_err() {
            return;
        }
        wake();
    }
}

/// What the app keeps of the live prediction of the open recording.
#[derive(Debug)]
pub struct LivePrediction {
    pub model: Arc<LiveModel>,
    pub predictor: Predictor,
    /// The recording carries its own predictions: none are made.
    pub recorded: bool,
    /// Predictions made, by frame: a frame decoded again (after the cache let it go) gets its own back.
    made: HashMap<usize, Made>,
    /// Frames the model failed on, and why (not asked again).
    pub failed: HashMap<usize, pipeline::Error>,
    /// The frame asked for last, until its prediction comes back (a newer request replaces it).
    asked: Option<usize>,
}

/// A prediction's messages (not the frame: its pixels belong to the memory-bounded frame cache).
#[derive(Debug)]
struct Made {
    bev_pred: BevMap,
    sda: SdaTrace,
    /// Against the frame's ground truth, when it has one.
    score: Option<FrameScore>,
}

impl LivePrediction {
    /// Starts predicting with `model`; `wake` repaints the window when a prediction is done.
    pub fn start(model: Arc<LiveModel>, wake: impl Fn() + Send + 'static) -> Self {
        let predictor = Predictor::start(model.clone(), wake);
        Self { model, predictor, recorded: false, made: HashMap::new(), failed: HashMap::new(), asked: None }
    }

    /// A new recording: what the model reads of it, and whether it carries predictions (then none are
    /// made).
    pub fn set_recording(&mut self, context: Arc<RecordingContext>, recorded: bool) {
        self.predictor.set_recording(context);
        self.recorded = recorded;
        self.made.clear();
        self.failed.clear();
        self.asked = None;
    }

    /// Asks for frame `index` unless it was just asked for (latest wins).
    pub fn ask(&mut self, index: usize, frame: Arc<ViewFrame>) {
        if self.asked != Some(index) {
            self.asked = Some(index);
            self.predictor.request(index, frame);
        }
    }

    /// The next prediction that came back, if any.
    pub fn poll(&mut self) -> Option<Prediction> {
        let prediction = self.predictor.poll()?;
        if self.asked == Some(prediction.index) {
            self.asked = None;
        }
        Some(prediction)
    }

    /// Keeps a finished prediction of frame `index`; its score against the frame's ground truth, if any.
    pub fn keep(&mut self, index: usize, predicted: &ViewFrame) -> Option<FrameScore> {
        let f = &predicted.frame;
        let (Some(bev_pred), Some(sda)) = (&f.bev_pred, &f.sda) else { return None };
        // A map that cannot be compared has no score (as in the loader's scoring); the BEV view says why.
        let score =
            f.bev_gt.as_ref().and_then(|gt| FrameScore::from_maps(index, f.stamp_ns, gt, bev_pred).ok());
        self.made.insert(index, Made { bev_pred: bev_pred.clone(), sda: sda.clone(), score: score.clone() });
        score
    }

    /// `decoded` (frame `index` decoded again) with the prediction made for it, if one was.
    pub fn merged(&self, index: usize, decoded: &ViewFrame) -> Option<Arc<ViewFrame>> {
        let made = self.made.get(&index)?;
        Some(Arc::new(with_prediction(decoded, made.bev_pred.clone(), made.sda.clone())))
    }

    /// The scores of the predicted frames (the recording's scoring run knows only recorded predictions).
    pub fn scores(&self) -> impl Iterator<Item = (usize, &FrameScore)> {
        self.made.iter().filter_map(|(&index, made)| Some((index, made.score.as_ref()?)))
    }

    /// Whether frame `index`, as `decoded`, is to be predicted: the recording has no predictions, the frame
    /// none either, and the model has not failed on it.
    pub fn wants(&self, index: usize, decoded: &ViewFrame) -> bool {
        !self.recorded && decoded.frame.bev_pred.is_none() && !self.failed.contains_key(&index)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;

    use recording::frames::{Frame, Panorama};
    use recording::image_decode::Rgb8Image;

    use super::*;

    fn frame(index: usize) -> Arc<ViewFrame> {
        let raw = Rgb8Image { width: 4, height: 2, data: vec![0; 24] };
        let frame = Frame::new(index, index as u64, Default::default(), Panorama::Raw(raw));
        Arc::new(ViewFrame::decode(frame, 8192))
    }

    fn no_recording() -> Arc<RecordingContext> {
        Arc::new(RecordingContext { tf: Arc::new(TfBuffer::new()), scans: None })
    }

    /// A predictor whose model reports each frame it starts on and finishes it on a go.
    struct Gated {
        predictor: Predictor,
        started: mpsc::Receiver<usize>,
        go: mpsc::Sender<()>,
    }

    fn gated() -> Gated {
        let (started_tx, started) = mpsc::channel();
        let (go, go_rx) = mpsc::channel::<()>();
        let go_rx = Mutex::new(go_rx);
        let predictor = Predictor::start_with(
            move |frame, _context| {
                let _ = started_tx.send(frame.frame.index);
                let _ = go_rx.lock().map(|rx| rx.recv());
                Ok(frame.clone())
            },
            || {},
        );
        Gated { predictor, started, go }
    }

    /// The next prediction (waiting up to 20 s for it).
    fn next(predictor: &Predictor) -> Option<Prediction> {
        for _ in 0..2000 {
            if let Some(prediction) = predictor.poll() {
                return Some(prediction);
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        None
    }

    fn wait_started(g: &Gated) -> usize {
        g.started.recv_timeout(std::time::Duration::from_secs(20)).expect("a frame started")
    }

    #[test]
    fn the_latest_request_wins_and_frames_left_are_not_predicted() {
        let mut g = gated();
        // Nothing is predicted before a recording is open.
        g.predictor.request(0, frame(0));
        assert_eq!(g.predictor.busy(), None);
        g.predictor.set_recording(no_recording());
        g.predictor.request(1, frame(1));
        assert_eq!(wait_started(&g), 1);
        // Scrubbing on while frame 1 runs: 2 is replaced by 3 before it starts; 1 again is running already.
        g.predictor.request(2, frame(2));
        g.predictor.request(3, frame(3));
        g.predictor.request(1, frame(1));
        g.predictor.request(3, frame(3));
        assert_eq!(g.predictor.busy(), Some(1));
        g.go.send(()).unwrap();
        let first = next(&g.predictor).expect("frame 1 predicted");
        assert_eq!(first.index, 1);
        assert_eq!(first.frame.unwrap().frame.index, 1);
        assert_eq!(wait_started(&g), 3);
        g.go.send(()).unwrap();
        assert_eq!(next(&g.predictor).map(|p| p.index), Some(3));
        assert!(g.started.try_recv().is_err(), "frame 2 was never predicted");
        assert!(g.predictor.poll().is_none());
    }

    #[test]
    fn a_new_recording_drops_the_predictions_of_the_old_one() {
        let mut g = gated();
        g.predictor.set_recording(no_recording());
        g.predictor.request(1, frame(1));
        assert_eq!(wait_started(&g), 1);
        g.predictor.request(2, frame(2));
        // Another recording opens while the old one's frame 1 runs (and its 2 waits).
        g.predictor.set_recording(no_recording());
        assert_eq!(g.predictor.busy(), None, "nothing of the new recording is asked for yet");
        g.predictor.request(5, frame(5));
        g.go.send(()).unwrap();
        assert_eq!(wait_started(&g), 5, "the old recording's frame 2 is not predicted");
        g.go.send(()).unwrap();
        // Frame 1 of the old recording came back first, and is not reported.
        assert_eq!(next(&g.predictor).map(|p| p.index), Some(5));
        assert!(g.predictor.poll().is_none());
    }

    #[test]
    fn a_bad_weights_file_or_option_is_an_error_that_names_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.safetensors");
        std::fs::write(&path, b"not a weights file").unwrap();
        let no_adjust = LogitAdjust { tau: 0.0 };
        let none = Accumulate::default();
        let err = format!("{:#}", LiveModel::load(&path, no_adjust, 10, none).unwrap_err());
        assert!(err.starts_with(&format!("loading {}", path.display())), "{err}");
        let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sample_logs/tiny.safetensors");
        let err = LiveModel::load(&tiny, no_adjust, 0, none).unwrap_err().to_string();
        assert!(err.contains("--trace-stride"), "{err}");
        let err = LiveModel::load(&tiny, LogitAdjust { tau: 3.0 }, 10, none).unwrap_err().to_string();
        assert!(err.contains("--logit-adjust"), "{err}");
        let err = LiveModel::load(&tiny, no_adjust, 10, Accumulate { seconds: Some(11.0) }).unwrap_err();
        assert!(err.to_string().contains("--accumulate"), "{err}");
        let model = LiveModel::load(&tiny, no_adjust, 10, Accumulate { seconds: Some(0.5) }).unwrap();
        assert_eq!(model.weights_path, tiny);
        assert_eq!(model.accumulate_s(), 0.5);
    }
}
