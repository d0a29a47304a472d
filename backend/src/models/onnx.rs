//! ONNX Runtime implementations of the image roles, through `ort` (rc.15, `load-dynamic`).
//!
//! The runtime library is loaded once per process from, in order: the config's `ort_dylib`,
//! env `ORT_DYLIB_PATH`, `<data-dir>/onnxruntime/libonnxruntime.so.1`. A model is an
//! [`OnnxImageModel`]: the image is resized to `input_size`, normalised `(pixel - mean) / std`
//! per RGB channel and laid out NCHW.
//!
//! Every session (every ONNX role, ISNet included) is opened on the models config's
//! `execution_provider` ([`ExecutionProvider`]: `auto` tries CUDA, then TensorRT, then takes the
//! CPU), and a line on stderr says which provider runs which model.

use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use image::{imageops::FilterType, GrayImage, RgbImage};
use ort::session::Session;
use ort::value::Tensor;
use zeroscene_core::geom::camera::PinholeCamera;

use super::config::{ExecutionProvider, OnnxConfig};
use super::roles::{
    Delighter, DepthEstimator, Inpainter, ModelError, PbrEstimator, Segmenter, SuperResolver, TextToImage,
};
use crate::input::DepthMap;

/// Where the installer puts ISNet, relative to the data dir.
pub const ISNET_RELATIVE_PATH: &str = "models/isnet/model.onnx";
/// Where the installer puts ONNX Runtime, relative to the data dir.
pub const ORT_RELATIVE_PATH: &str = "onnxruntime/libonnxruntime.so.1";

thread_local! {
    /// The cancel flag of ONNX runs started on this thread (see [`with_cancel`]).
    static CANCEL: RefCell<Option<Arc<AtomicBool>>> = const { RefCell::new(None) };
}

/// How often a running inference looks at its cancel flag.
pub const CANCEL_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// Runs `f` with `flag` as the cancel flag of every ONNX run that `f` starts on this thread:
/// once the flag is set, a run in progress is stopped through `RunOptions::terminate` and
/// returns [`ModelError::Cancelled`]. (The role traits take no token; the pipeline sets it
/// around its model calls.)
pub fn with_cancel<T>(flag: Arc<AtomicBool>, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<Arc<AtomicBool>>);
    impl Drop for Restore {
        fn drop(&mut self) {
            let prev = self.0.take();
            CANCEL.with(|c| *c.borrow_mut() = prev);
        }
    }
    let _restore = Restore(CANCEL.with(|c| c.replace(Some(flag))));
    f()
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// Locates ONNX Runtime and creates the process-wide environment on first use.
#[derive(Debug, Clone)]
pub struct OrtRuntime {
    dylib: Option<PathBuf>,
    intra_threads: Option<usize>,
    execution_provider: ExecutionProvider,
}

impl OrtRuntime {
    pub fn new(configured: Option<PathBuf>, data_dir: &Path, intra_threads: Option<usize>) -> Self {
        let dylib = configured
            .or_else(|| std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from))
            .or_else(|| Some(data_dir.join(ORT_RELATIVE_PATH)))
            .filter(|p| p.is_file());
        Self { dylib, intra_threads, execution_provider: ExecutionProvider::Auto }
    }

    /// The execution provider of the sessions it opens (default [`ExecutionProvider::Auto`]).
    #[must_use]
    pub fn with_execution_provider(mut self, execution_provider: ExecutionProvider) -> Self {
        self.execution_provider = execution_provider;
        self
    }

    /// A session builder with the configured execution provider registered, and the provider's
    /// name (`CUDAExecutionProvider`, `TensorrtExecutionProvider`, `CPUExecutionProvider`) plus
    /// why the ones tried before it were not taken (`auto`).
    fn builder(
        &self,
        env: &ort::environment::Environment,
    ) -> Result<(ort::session::builder::SessionBuilder, String), ModelError> {
        use ort::ep::ExecutionProvider as _;
        let plain = || Session::builder(env).map_err(|e| ModelError::Onnx(e.to_string()));
        // Registers one provider, failing when it is not in the runtime or does not register.
        let register = |name: &'static str,
                        available: ort::Result<bool>,
                        ep: ort::ep::ExecutionProviderDispatch|
         -> Result<ort::session::builder::SessionBuilder, String> {
            if !available.unwrap_or(false) {
                return Err(format!("{name} is not in this ONNX Runtime build"));
            }
            plain().map_err(|e| e.to_string())?.with_execution_providers([ep.error_on_failure()]).map_err(|e| {
                format!(
                    "{name} did not register: {}",
                    e.to_string().lines().map(str::trim).find(|l| !l.is_empty()).unwrap_or_default()
                )
            })
        };
        let cuda = || register(ort::ep::CUDA::NAME, ort::ep::CUDA::is_available(), ort::ep::CUDA::default().build());
        let tensorrt = || {
            register(ort::ep::TensorRT::NAME, ort::ep::TensorRT::is_available(), ort::ep::TensorRT::default().build())
        };
        let cpu = "CPUExecutionProvider".to_owned();
        match self.execution_provider {
            ExecutionProvider::Cpu => Ok((plain()?, cpu)),
            ExecutionProvider::Cuda => Ok((
                cuda().map_err(|e| ModelError::Onnx(format!("execution_provider = \"cuda\": {e}")))?,
                ort::ep::CUDA::NAME.to_owned(),
            )),
            ExecutionProvider::Tensorrt => Ok((
                tensorrt().map_err(|e| ModelError::Onnx(format!("execution_provider = \"tensorrt\": {e}")))?,
                ort::ep::TensorRT::NAME.to_owned(),
            )),
            ExecutionProvider::Auto => {
                let mut skipped = Vec::new();
                for (name, attempt) in [
                    (ort::ep::CUDA::NAME, &cuda as &dyn Fn() -> Result<ort::session::builder::SessionBuilder, String>),
                    (ort::ep::TensorRT::NAME, &tensorrt),
                ] {
                    match attempt() {
                        Ok(b) => return Ok((b, format!("{name} (auto)"))),
                        Err(why) => skipped.push(why),
                    }
                }
                Ok((plain()?, format!("{cpu} (auto: {})", skipped.join("; "))))
            }
        }
    }

    pub fn dylib_path(&self) -> Option<&Path> {
        self.dylib.as_deref()
    }

    fn environment(&self) -> Result<&'static ort::environment::Environment, ModelError> {
        let result = ENVIRONMENT.get_or_init(|| {
            let path = self.dylib.as_ref().ok_or_else(|| {
                "ONNX Runtime not found (set ort_dylib in the models config, ORT_DYLIB_PATH, or run scripts/install_models.sh)".to_owned()
            })?;
            ort::init_from(path)
                .map_err(|e| format!("loading {}: {e}", path.display()))?
                .with_name("zeroscene")
                .build()
                .map_err(|e| e.to_string())
        });
        result.as_ref().map_err(|e| ModelError::Onnx(e.clone()))
    }

    /// Opens a session on a model file.
    ///
    /// # Errors
    /// [`ModelError::Onnx`] when the runtime or the model cannot be loaded.
    pub fn session(&self, model: &Path) -> Result<Session, ModelError> {
        let env = self.environment()?;
        let e = |e: ort::Error| ModelError::Onnx(format!("{}: {e}", model.display()));
        let (mut builder, provider) = self.builder(env)?;
        if let Some(n) = self.intra_threads {
            builder = builder.with_intra_threads(n).map_err(|err| ModelError::Onnx(err.to_string()))?;
        }
        let session = builder.commit_from_file(model).map_err(e)?;
        eprintln!("zeroscene: ONNX Runtime runs {} on {provider}", model.display());
        Ok(session)
    }

    /// Opens a session on model bytes held in memory (tests build tiny graphs this way).
    ///
    /// # Errors
    /// [`ModelError::Onnx`] when the runtime or the model cannot be loaded.
    pub fn session_from_memory(&self, bytes: &[u8]) -> Result<Session, ModelError> {
        let env = self.environment()?;
        let e = |e: ort::Error| ModelError::Onnx(e.to_string());
        let (mut builder, _provider) = self.builder(env)?;
        builder.commit_from_memory(bytes).map_err(e)
    }
}

/// A tensor going in or coming out: shape and row-major f32 data.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorF32 {
    pub shape: Vec<i64>,
    pub data: Vec<f32>,
}

/// An image model behind a session, with its pre/post-processing config.
pub struct OnnxImageModel {
    session: Mutex<Session>,
    pub config: OnnxConfig,
    input_names: Vec<String>,
    output_name: String,
}

impl OnnxImageModel {
    /// Loads `config.path` (relative paths are relative to `data_dir`).
    ///
    /// # Errors
    /// [`ModelError`] when the model is missing or invalid, or its layout is not NCHW.
    pub fn load(ort: &OrtRuntime, mut config: OnnxConfig, data_dir: &Path) -> Result<Self, ModelError> {
        if config.path.is_relative() {
            config.path = data_dir.join(&config.path);
        }
        if !config.path.is_file() {
            return Err(ModelError::Config(format!("ONNX model {} not found", config.path.display())));
        }
        let session = ort.session(&config.path)?;
        Self::from_session(session, config)
    }

    /// # Errors
    /// [`ModelError::Config`] for an unsupported layout or a zero input size.
    pub fn from_session(session: Session, config: OnnxConfig) -> Result<Self, ModelError> {
        if !config.layout.eq_ignore_ascii_case("NCHW") {
            return Err(ModelError::Config(format!("layout `{}` is not supported (only NCHW)", config.layout)));
        }
        if config.input_size[0] == 0 || config.input_size[1] == 0 || config.std.contains(&0.0) {
            return Err(ModelError::Config("input_size and std must be non-zero".to_owned()));
        }
        let input_names = if config.inputs.is_empty() {
            session.inputs().iter().map(|o| o.name().to_owned()).collect()
        } else {
            config.inputs.clone()
        };
        let output_name = match &config.output {
            Some(o) => o.clone(),
            None => session
                .outputs()
                .first()
                .map(|o| o.name().to_owned())
                .ok_or_else(|| ModelError::Config("model has no outputs".to_owned()))?,
        };
        Ok(Self { session: Mutex::new(session), config, input_names, output_name })
    }

    pub fn name(&self) -> String {
        let stem = self.config.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        format!("onnx:{}", self.config.name.clone().unwrap_or(stem))
    }

    /// Resizes and normalises an RGB image into a [1, 3, H, W] tensor.
    pub fn image_tensor(&self, image: &RgbImage) -> TensorF32 {
        let [w, h] = self.config.input_size;
        let resized = if image.dimensions() == (w, h) {
            image.clone()
        } else {
            image::imageops::resize(image, w, h, FilterType::Triangle)
        };
        let plane = (w as usize) * (h as usize);
        let mut data = vec![0.0f32; 3 * plane];
        for (i, p) in resized.pixels().enumerate() {
            for c in 0..3 {
                data[c * plane + i] = (f32::from(p.0[c]) - self.config.mean[c]) / self.config.std[c];
            }
        }
        TensorF32 { shape: vec![1, 3, i64::from(h), i64::from(w)], data }
    }

    /// A [1, 1, H, W] mask tensor (1 where `mask` > 127).
    pub fn mask_tensor(&self, mask: &GrayImage) -> TensorF32 {
        let [w, h] = self.config.input_size;
        let resized = image::imageops::resize(mask, w, h, FilterType::Nearest);
        TensorF32 {
            shape: vec![1, 1, i64::from(h), i64::from(w)],
            data: resized.pixels().map(|p| if p.0[0] > 127 { 1.0 } else { 0.0 }).collect(),
        }
    }

    /// Runs the graph on tensors given in input order; returns the configured output.
    ///
    /// # Errors
    /// [`ModelError::Onnx`] when the run fails or the output is not f32.
    pub fn run(&self, inputs: Vec<TensorF32>) -> Result<TensorF32, ModelError> {
        let name = [self.output_name.clone()];
        let mut out = self.run_outputs(inputs, &name)?;
        out.pop().ok_or_else(|| ModelError::BadOutput(format!("no output `{}`", self.output_name)))
    }

    /// The graph's output names, in order.
    ///
    /// # Errors
    /// [`ModelError::Onnx`] when the session lock is poisoned.
    pub fn output_names(&self) -> Result<Vec<String>, ModelError> {
        let session = self.session.lock().map_err(|_| ModelError::Onnx("session lock poisoned".to_owned()))?;
        Ok(session.outputs().iter().map(|o| o.name().to_owned()).collect())
    }

    /// [`Self::run`] returning the named outputs, in the order of `names`.
    ///
    /// # Errors
    /// [`ModelError::Onnx`] when the run fails, [`ModelError::BadOutput`] when an output is
    /// missing or not f32.
    pub fn run_outputs(&self, inputs: Vec<TensorF32>, names: &[String]) -> Result<Vec<TensorF32>, ModelError> {
        if inputs.len() != self.input_names.len() {
            return Err(ModelError::Onnx(format!(
                "model takes {} inputs, got {}",
                self.input_names.len(),
                inputs.len()
            )));
        }
        let e = |e: ort::Error| ModelError::Onnx(e.to_string());
        let mut values = Vec::with_capacity(inputs.len());
        for (name, t) in self.input_names.iter().zip(inputs) {
            let tensor = Tensor::from_array((t.shape, t.data)).map_err(e)?;
            values.push((std::borrow::Cow::<str>::from(name.clone()), ort::session::SessionInputValue::from(tensor)));
        }
        let mut session = self.session.lock().map_err(|_| ModelError::Onnx("session lock poisoned".to_owned()))?;
        let cancel = CANCEL.with(|c| c.borrow().clone());
        let options;
        let outputs = match &cancel {
            None => session.run(values).map_err(e)?,
            Some(flag) => {
                if flag.load(Ordering::SeqCst) {
                    return Err(ModelError::Cancelled);
                }
                options = ort::session::RunOptions::new().map_err(e)?;
                let finished = AtomicBool::new(false);
                let result = std::thread::scope(|scope| {
                    // Watches the flag while the run lasts; terminate() makes the run return.
                    scope.spawn(|| {
                        while !finished.load(Ordering::SeqCst) {
                            if flag.load(Ordering::SeqCst) {
                                let _ = options.terminate();
                                return;
                            }
                            std::thread::sleep(CANCEL_POLL);
                        }
                    });
                    let r = session.run_with_options(values, &options);
                    finished.store(true, Ordering::SeqCst);
                    r
                });
                match result {
                    Ok(o) => o,
                    Err(_) if flag.load(Ordering::SeqCst) => return Err(ModelError::Cancelled),
                    Err(err) => return Err(e(err)),
                }
            }
        };
        names
            .iter()
            .map(|name| {
                let value = outputs.get(name).ok_or_else(|| ModelError::BadOutput(format!("no output `{name}`")))?;
                let (shape, data) = value.try_extract_tensor::<f32>().map_err(e)?;
                Ok(TensorF32 { shape: shape.iter().copied().collect(), data: data.to_vec() })
            })
            .collect()
    }

    /// Interprets a [1, 3, H, W] output as an RGB image (`value * output_std + output_mean`).
    ///
    /// # Errors
    /// [`ModelError::BadOutput`] for another shape.
    pub fn rgb_from_output(&self, t: &TensorF32) -> Result<RgbImage, ModelError> {
        let [_, c, h, w] = t.shape[..] else {
            return Err(ModelError::BadOutput(format!("expected [1,3,H,W], got {:?}", t.shape)));
        };
        if c != 3 || h <= 0 || w <= 0 {
            return Err(ModelError::BadOutput(format!("expected [1,3,H,W], got {:?}", t.shape)));
        }
        let (w, h) = (w as u32, h as u32);
        let plane = (w as usize) * (h as usize);
        Ok(RgbImage::from_fn(w, h, |x, y| {
            let i = (y as usize) * (w as usize) + x as usize;
            image::Rgb(std::array::from_fn(|k| {
                (t.data[k * plane + i] * self.config.output_std[k] + self.config.output_mean[k])
                    .round()
                    .clamp(0.0, 255.0) as u8
            }))
        }))
    }
}

/// Reads a [.., H, W] single-channel output plane as f32 values with its size.
fn single_plane(t: &TensorF32) -> Result<(u32, u32, &[f32]), ModelError> {
    let n = t.shape.len();
    if n < 2 || t.shape[..n - 2].iter().product::<i64>() != 1 {
        return Err(ModelError::BadOutput(format!("expected a single [H,W] plane, got {:?}", t.shape)));
    }
    let (h, w) = (t.shape[n - 2], t.shape[n - 1]);
    if h <= 0 || w <= 0 || (h * w) as usize != t.data.len() {
        return Err(ModelError::BadOutput(format!("bad output shape {:?}", t.shape)));
    }
    Ok((w as u32, h as u32, &t.data))
}

/// Salient-object segmentation (ISNet and models with its interface: one image in, one mask in 0..1 out).
pub struct OnnxSegmenter(OnnxImageModel);

impl OnnxSegmenter {
    pub fn new(model: OnnxImageModel) -> Self {
        Self(model)
    }
}

impl Segmenter for OnnxSegmenter {
    fn implementation(&self) -> String {
        self.0.name()
    }
    fn segment(&self, image: &RgbImage) -> Result<GrayImage, ModelError> {
        let out = self.0.run(vec![self.0.image_tensor(image)])?;
        let (w, h, data) = single_plane(&out)?;
        let mask = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([(data[(y * w + x) as usize].clamp(0.0, 1.0) * 255.0).round() as u8])
        });
        Ok(image::imageops::resize(&mask, image.width(), image.height(), FilterType::Triangle))
    }
}

/// Monocular metric depth (one image in, one [1,1,H,W] or [1,H,W] depth plane in metres out).
pub struct OnnxDepth(OnnxImageModel);

impl OnnxDepth {
    pub fn new(model: OnnxImageModel) -> Self {
        Self(model)
    }
}

impl DepthEstimator for OnnxDepth {
    fn implementation(&self) -> String {
        self.0.name()
    }
    fn estimate(&self, image: &RgbImage, _camera: &PinholeCamera) -> Result<DepthMap, ModelError> {
        let out = self.0.run(vec![self.0.image_tensor(image)])?;
        let (w, h, data) = single_plane(&out)?;
        let plane = image::ImageBuffer::<image::Luma<f32>, Vec<f32>>::from_raw(w, h, data.to_vec())
            .ok_or_else(|| ModelError::BadOutput("depth plane size".to_owned()))?;
        let resized = image::imageops::resize(&plane, image.width(), image.height(), FilterType::Triangle);
        Ok(DepthMap { width: image.width(), height: image.height(), depth_m: resized.into_raw() })
    }
}

/// LaMa-style inpainting: inputs `image` [1,3,H,W] and `mask` [1,1,H,W], output [1,3,H,W].
pub struct OnnxInpainter(OnnxImageModel);

impl OnnxInpainter {
    pub fn new(model: OnnxImageModel) -> Self {
        Self(model)
    }
}

impl Inpainter for OnnxInpainter {
    fn implementation(&self) -> String {
        self.0.name()
    }
    fn inpaint(&self, image: &RgbImage, mask: &GrayImage, _prompt: &str) -> Result<RgbImage, ModelError> {
        let out = self.0.run(vec![self.0.image_tensor(image), self.0.mask_tensor(mask)])?;
        let filled = image::imageops::resize(
            &self.0.rgb_from_output(&out)?,
            image.width(),
            image.height(),
            FilterType::Lanczos3,
        );
        Ok(super::embedded::composite(image, &filled, mask))
    }
}

/// Image-to-image models (super-resolution, delighting, PBR): one image in, one image out.
pub struct OnnxImageToImage(OnnxImageModel);

impl OnnxImageToImage {
    pub fn new(model: OnnxImageModel) -> Self {
        Self(model)
    }
    fn apply(&self, image: &RgbImage) -> Result<RgbImage, ModelError> {
        let out = self.0.run(vec![self.0.image_tensor(image)])?;
        self.0.rgb_from_output(&out)
    }
}

impl SuperResolver for OnnxImageToImage {
    fn implementation(&self) -> String {
        self.0.name()
    }
    /// The network's own factor is used; the result is resized to exactly `factor` x the input.
    fn upscale(&self, image: &RgbImage, factor: u32) -> Result<RgbImage, ModelError> {
        let out = self.apply(image)?;
        Ok(image::imageops::resize(&out, image.width() * factor, image.height() * factor, FilterType::Lanczos3))
    }
}

impl Delighter for OnnxImageToImage {
    fn implementation(&self) -> String {
        self.0.name()
    }
    fn delight(&self, image: &RgbImage) -> Result<RgbImage, ModelError> {
        Ok(image::imageops::resize(&self.apply(image)?, image.width(), image.height(), FilterType::Lanczos3))
    }
}

impl PbrEstimator for OnnxImageToImage {
    fn implementation(&self) -> String {
        self.0.name()
    }
    fn metallic_roughness(&self, albedo: &RgbImage) -> Result<RgbImage, ModelError> {
        Ok(image::imageops::resize(&self.apply(albedo)?, albedo.width(), albedo.height(), FilterType::Triangle))
    }
}

/// Condition-image generators exported to ONNX (e.g. a normal-map-to-colour network): the
/// geometry condition goes in, an image comes out. ONNX exports carry no tokenizer, so this
/// implementation refuses a non-empty prompt instead of silently ignoring it; use an HTTP
/// generator for prompted generation.
pub struct OnnxConditionToImage(OnnxImageModel);

impl OnnxConditionToImage {
    pub fn new(model: OnnxImageModel) -> Self {
        Self(model)
    }
}

impl TextToImage for OnnxConditionToImage {
    fn implementation(&self) -> String {
        self.0.name()
    }
    fn generate(
        &self,
        prompt: &str,
        condition: &RgbImage,
        known: Option<(&RgbImage, &GrayImage)>,
    ) -> Result<RgbImage, ModelError> {
        if !prompt.trim().is_empty() {
            return Err(ModelError::Unavailable {
                role: "text_to_image",
                reason: "the ONNX generator takes no text prompt".to_owned(),
            });
        }
        let out = self.0.run(vec![self.0.image_tensor(condition)])?;
        let generated = image::imageops::resize(
            &self.0.rgb_from_output(&out)?,
            condition.width(),
            condition.height(),
            FilterType::Lanczos3,
        );
        Ok(match known {
            Some((img, unknown_mask)) => super::embedded::composite(img, &generated, unknown_mask),
            None => generated,
        })
    }
}
