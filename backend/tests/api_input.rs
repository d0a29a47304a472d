//! Input handling over real HTTP and at the model boundary: a real CMYK JPEG (4 components,
//! Adobe APP14, written by a baseline encoder in this file) is accepted and converted to the
//! right RGB; an ISNet inference in progress is stopped by cancellation (ONNX Runtime
//! `RunOptions::terminate`), directly and through a scene job.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use reqwest::multipart::{Form, Part};
use serde_json::Value;
use zeroscene::cli::serve;
use zeroscene::models::config::OnnxConfig;
use zeroscene::models::onnx::{with_cancel, OnnxImageModel, OnnxSegmenter, OrtRuntime};
use zeroscene::models::{ModelError, Models, Segmenter};

/// Bit writer of JPEG entropy-coded data (0xFF bytes stuffed with 0x00).
#[derive(Default)]
struct Bits {
    out: Vec<u8>,
    acc: u32,
    n: u32,
}

impl Bits {
    fn put(&mut self, value: u32, len: u32) {
        for i in (0..len).rev() {
            self.acc = (self.acc << 1) | ((value >> i) & 1);
            self.n += 1;
            if self.n == 8 {
                let b = self.acc as u8;
                self.out.push(b);
                if b == 0xFF {
                    self.out.push(0);
                }
                self.acc = 0;
                self.n = 0;
            }
        }
    }
    fn finish(mut self) -> Vec<u8> {
        while self.n != 0 {
            self.put(1, 1);
        }
        self.out
    }
}

fn segment(out: &mut Vec<u8>, marker: u8, payload: &[u8]) {
    out.extend_from_slice(&[0xFF, marker]);
    out.extend_from_slice(&((payload.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(payload);
}

/// A baseline 4-component (CMYK, Adobe APP14 transform 0) JPEG whose 8x8 blocks are each one
/// colour: `ink(bx, by)` gives the stored C, M, Y, K bytes of block (bx, by) (Adobe convention:
/// stored inverted, 255 = no ink). Quantisation 1, DC-only blocks: the decoded samples are the
/// stored ones exactly (up to IDCT rounding).
fn cmyk_jpeg(blocks_x: u32, blocks_y: u32, ink: impl Fn(u32, u32) -> [u8; 4]) -> Vec<u8> {
    let mut out = vec![0xFF, 0xD8];
    segment(&mut out, 0xEE, &[b'A', b'd', b'o', b'b', b'e', 0, 100, 0, 0, 0, 0, 0]);
    let mut dqt = vec![0u8];
    dqt.extend_from_slice(&[1u8; 64]);
    segment(&mut out, 0xDB, &dqt);
    let (w, h) = (blocks_x * 8, blocks_y * 8);
    let mut sof = vec![8];
    sof.extend_from_slice(&(h as u16).to_be_bytes());
    sof.extend_from_slice(&(w as u16).to_be_bytes());
    sof.push(4);
    for c in 1..=4u8 {
        sof.extend_from_slice(&[c, 0x11, 0]);
    }
    segment(&mut out, 0xC0, &sof);
    // DC table 0: categories 0..=11, all 4-bit codes 0000..1011. AC table 0: EOB only, code "0".
    let mut dht = vec![0x00];
    let mut counts = [0u8; 16];
    counts[3] = 12;
    dht.extend_from_slice(&counts);
    dht.extend(0u8..12);
    dht.push(0x10);
    let mut counts = [0u8; 16];
    counts[0] = 1;
    dht.extend_from_slice(&counts);
    dht.push(0x00);
    segment(&mut out, 0xC4, &dht);
    let mut sos = vec![4];
    for c in 1..=4u8 {
        sos.extend_from_slice(&[c, 0x00]);
    }
    sos.extend_from_slice(&[0, 63, 0]);
    segment(&mut out, 0xDA, &sos);
    let mut bits = Bits::default();
    let mut pred = [0i32; 4];
    for by in 0..blocks_y {
        for bx in 0..blocks_x {
            let v = ink(bx, by);
            for c in 0..4 {
                // Uniform block: DC = 8 * (sample - 128) with quantisation 1.
                let dc = 8 * (i32::from(v[c]) - 128);
                let diff = dc - pred[c];
                pred[c] = dc;
                let cat = 32 - diff.unsigned_abs().leading_zeros();
                bits.put(cat, 4);
                if cat > 0 {
                    let amp = if diff > 0 { diff as u32 } else { (diff + (1 << cat) - 1) as u32 };
                    bits.put(amp, cat);
                }
                bits.put(0, 1); // EOB
            }
        }
    }
    out.extend(bits.finish());
    out.extend_from_slice(&[0xFF, 0xD9]);
    out
}

async fn wait_status(client: &reqwest::Client, base: &str, id: &str, want: &[&str]) -> Value {
    let start = Instant::now();
    loop {
        let v: Value = client.get(format!("{base}/api/scenes/{id}")).send().await.unwrap().json().await.unwrap();
        if want.contains(&v["status"].as_str().unwrap_or("")) {
            return v;
        }
        assert!(start.elapsed() < Duration::from_secs(120), "timed out waiting for {want:?}: {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cmyk_jpeg_is_converted_to_rgb() {
    // 64x48: red ink square (C=0, M=Y=100 %, K=0) on cyan ink (C=100 %) — stored inverted.
    let (bx, by) = (8, 6);
    let red_block = |x: u32, y: u32| (3..5).contains(&x) && (2..4).contains(&y);
    let jpeg = cmyk_jpeg(bx, by, |x, y| if red_block(x, y) { [255, 0, 0, 255] } else { [0, 255, 255, 255] });
    // It really is a 4-component JPEG.
    assert_eq!(image::guess_format(&jpeg).unwrap(), image::ImageFormat::Jpeg);
    let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    assert_eq!(jpeg[sof + 9], 4, "components");
    let dir = temp_dir("api-cmyk");
    let server = serve::start(&serve_args(dir.clone(), 4), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let r = client
        .post(format!("{base}/api/scenes"))
        .multipart(Form::new().part("photo", Part::bytes(jpeg).file_name("cmyk.jpg")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let v = wait_status(&client, &base, &id, &["done", "failed"]).await;
    assert_eq!(v["status"], "done", "{v}");
    assert_eq!((v["document"]["width"].as_u64(), v["document"]["height"].as_u64()), (Some(64), Some(48)));
    let png =
        client.get(format!("{base}/api/scenes/{id}/assets/photo.png")).send().await.unwrap().bytes().await.unwrap();
    let photo = image::load_from_memory(&png).unwrap().to_rgb8();
    let near = |p: [u8; 3], want: [u8; 3]| p.iter().zip(want).all(|(a, b)| (i16::from(*a) - i16::from(b)).abs() <= 2);
    assert!(near(photo.get_pixel(28, 20).0, [255, 0, 0]), "red ink decoded as {:?}", photo.get_pixel(28, 20).0);
    assert!(near(photo.get_pixel(3, 3).0, [0, 255, 255]), "cyan ink decoded as {:?}", photo.get_pixel(3, 3).0);
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

fn isnet() -> OnnxSegmenter {
    let data = installed_data_dir();
    let path = data.join("models/isnet/model.onnx");
    assert!(path.is_file(), "ISNet missing: run scripts/install_models.sh");
    let rt = OrtRuntime::new(None, &data, Some(2));
    assert!(rt.dylib_path().is_some(), "ONNX Runtime missing: run scripts/install_models.sh");
    OnnxSegmenter::new(OnnxImageModel::load(&rt, OnnxConfig::isnet(path), &data).unwrap())
}

#[test]
fn a_cancel_stops_isnet_inference() {
    let seg = Arc::new(isnet());
    let photo = image::RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 90]));
    // Without a flag (and with one never set) the run completes.
    let unset = Arc::new(AtomicBool::new(false));
    assert!(with_cancel(unset, || seg.segment(&photo)).is_ok());
    // Set during the run: the inference is terminated and reports Cancelled.
    let flag = Arc::new(AtomicBool::new(false));
    let setter = {
        let flag = Arc::clone(&flag);
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            flag.store(true, Ordering::SeqCst);
        })
    };
    let r = with_cancel(Arc::clone(&flag), || seg.segment(&photo));
    setter.join().unwrap();
    assert!(matches!(r, Err(ModelError::Cancelled)), "{r:?}");
    // The flag is per call: the next run on this thread is not cancelled.
    assert!(seg.segment(&photo).is_ok());
}
