//! The object-store side of the job files against a real S3-compatible server (s3s-fs on
//! loopback): whole writes and reads, a multipart upload of a large file, a streamed and a
//! presigned download, removal of one file and of a job's folder.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use futures_util::StreamExt;
use zeroscene::jobs::files::{Download, Files, S3Settings, MULTIPART_BYTES};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn files_round_trip_through_s3() {
    let s3 = common::shared::TestS3::start();
    for (k, v) in s3.env() {
        std::env::set_var(k, v);
    }
    let settings = |presign| S3Settings {
        url: format!("s3://{}/files-test/", common::shared::S3_BUCKET),
        endpoint: Some(s3.endpoint.clone()),
        presign,
    };
    let files = Files::s3(&settings(None)).unwrap();
    let big: Vec<u8> = (0..MULTIPART_BYTES + 3 * 1024 * 1024).map(|i| (i * 7 % 251) as u8).collect();
    let files = std::sync::Arc::new(files);
    let f = std::sync::Arc::clone(&files);
    let big2 = big.clone();
    tokio::task::spawn_blocking(move || {
        f.put("job1/small.bin", b"hello").unwrap();
        f.put("job1/big.bin", &big2).unwrap();
        f.put("job1/edits/e1/view-00.png", b"png").unwrap();
        assert_eq!(f.get("job1/small.bin").unwrap().as_deref(), Some(&b"hello"[..]));
        assert_eq!(f.get("job1/big.bin").unwrap().unwrap(), big2);
        assert_eq!(f.get("job1/missing.bin").unwrap(), None);
        // Overwrites replace whole.
        f.put("job1/small.bin", b"bye").unwrap();
        assert_eq!(f.get("job1/small.bin").unwrap().as_deref(), Some(&b"bye"[..]));
    })
    .await
    .unwrap();
    // The multipart upload left one object (no parts behind), under the prefix.
    let keys = s3.keys("files-test");
    assert!(keys.iter().any(|k| k == "files-test/job1/big.bin"), "{keys:?}");
    // A streamed download gives the bytes in chunks.
    match files.stream("job1/big.bin").await.unwrap() {
        Some(Download::Stream(mut chunks)) => {
            let mut got = Vec::new();
            while let Some(c) = chunks.next().await {
                got.extend_from_slice(&c.unwrap());
            }
            assert_eq!(got, big);
        }
        _ => panic!("expected a stream"),
    }
    assert!(files.stream("job1/missing.bin").await.unwrap().is_none());
    // Presigned: a URL the store answers without other credentials.
    let presigning = Files::s3(&settings(Some(Duration::from_secs(60)))).unwrap();
    let Some(Download::Redirect(url)) = presigning.stream("job1/small.bin").await.unwrap() else {
        panic!("expected a presigned URL")
    };
    let plain = reqwest::Client::new();
    assert_eq!(plain.get(&url).send().await.unwrap().bytes().await.unwrap().as_ref(), b"bye");
    assert!(presigning.stream("job1/missing.bin").await.unwrap().is_none());
    let f = std::sync::Arc::clone(&files);
    tokio::task::spawn_blocking(move || {
        f.delete("job1/small.bin").unwrap();
        f.delete("job1/small.bin").unwrap();
        assert_eq!(f.get("job1/small.bin").unwrap(), None);
        f.delete_all("job1");
        assert_eq!(f.get("job1/edits/e1/view-00.png").unwrap(), None);
        assert_eq!(f.get("job1/big.bin").unwrap(), None);
    })
    .await
    .unwrap();
    // Dropped on the test's runtime, as a stopping server drops its store.
    drop(presigning);
    drop(files);
}
