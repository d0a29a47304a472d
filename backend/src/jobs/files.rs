//! The files of jobs and edits: a local folder (the embedded default) or an S3-compatible object
//! store (`--store s3://BUCKET/PREFIX`), under the same keys: `<job>/<name>` and
//! `<job>/edits/<edit>/<name>`. Keys are built by [`super::store::Store`] from valid ids and
//! fixed or validated names only.
//!
//! The object store is `object_store`'s S3 client, driven by a small runtime of its own (so the
//! synchronous callers, worker threads and `spawn_blocking` closures, can wait on it from any
//! context). Large files go up as multipart uploads; downloads stream in chunks
//! ([`Files::stream`]) or, when configured, answer with a presigned URL.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use futures_util::StreamExt;
use object_store::{ObjectStore, ObjectStoreExt};

use super::store_error::{write_atomic, StoreError};

/// Files at least this large are uploaded in parts (S3's minimum part size is 5 MiB).
pub const MULTIPART_BYTES: usize = 8 << 20;
const PART_BYTES: usize = 5 << 20;

/// Settings of an S3-compatible store.
#[derive(Debug, Clone)]
pub struct S3Settings {
    /// `s3://BUCKET/PREFIX` (the prefix may be empty).
    pub url: String,
    /// A custom endpoint (MinIO, s3s-fs, Ceph...): path-style requests, plain HTTP allowed.
    pub endpoint: Option<String>,
    /// Downloads answer with a presigned URL valid this long instead of passing the bytes.
    pub presign: Option<Duration>,
}

/// A chunked download.
pub type ByteStream = futures_util::stream::BoxStream<'static, Result<bytes::Bytes, std::io::Error>>;

pub struct ObjectFiles {
    store: Arc<object_store::aws::AmazonS3>,
    prefix: String,
    /// Always `Some` until dropped.
    rt: Option<tokio::runtime::Runtime>,
    presign: Option<Duration>,
}

impl Drop for ObjectFiles {
    fn drop(&mut self) {
        // The store may be dropped on an async runtime's thread (a server stopping), where a
        // runtime cannot be shut down by blocking.
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

/// Where the files are.
pub enum Files {
    Local(PathBuf),
    Object(Box<ObjectFiles>),
}

fn object_error(key: &str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Object(format!("{key}: {e}"))
}

impl ObjectFiles {
    fn path(&self, key: &str) -> object_store::path::Path {
        object_store::path::Path::from(format!("{}{key}", self.prefix))
    }

    /// Runs `fut` on the store's runtime.
    fn spawn<R: Send + 'static>(
        &self,
        fut: impl std::future::Future<Output = R> + Send + 'static,
    ) -> Result<tokio::task::JoinHandle<R>, StoreError> {
        let rt = self.rt.as_ref().ok_or_else(|| StoreError::Object("the object store is shut down".to_owned()))?;
        Ok(rt.spawn(fut))
    }

    /// Runs `fut` on the store's runtime and waits (from any context, async or not).
    fn block<R: Send + 'static>(
        &self,
        fut: impl std::future::Future<Output = R> + Send + 'static,
    ) -> Result<R, StoreError> {
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        self.spawn(async move {
            let _ = tx.send(fut.await);
        })?;
        rx.recv().map_err(|_| StoreError::Object("the object store's runtime stopped".to_owned()))
    }
}

impl Files {
    /// Opens an S3-compatible store. Credentials come from the usual environment variables
    /// (`AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_SESSION_TOKEN`, `AWS_REGION`...).
    ///
    /// # Errors
    /// [`StoreError::Object`] for a bad URL or settings.
    pub fn s3(settings: &S3Settings) -> Result<Self, StoreError> {
        let rest = settings
            .url
            .strip_prefix("s3://")
            .ok_or_else(|| StoreError::Object(format!("--store must be s3://BUCKET/PREFIX, got `{}`", settings.url)))?;
        let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
        if bucket.is_empty() {
            return Err(StoreError::Object("--store s3://BUCKET/PREFIX: no bucket".to_owned()));
        }
        let prefix = prefix.trim_matches('/');
        let prefix = if prefix.is_empty() { String::new() } else { format!("{prefix}/") };
        crate::models::http::install_crypto_provider();
        let mut b = object_store::aws::AmazonS3Builder::from_env().with_bucket_name(bucket);
        if std::env::var_os("AWS_REGION").is_none() && std::env::var_os("AWS_DEFAULT_REGION").is_none() {
            b = b.with_region("us-east-1");
        }
        if let Some(endpoint) = &settings.endpoint {
            b = b.with_endpoint(endpoint).with_allow_http(true).with_virtual_hosted_style_request(false);
        }
        let store = b.build().map_err(|e| StoreError::Object(format!("S3 settings: {e}")))?;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("zs-s3")
            .enable_all()
            .build()
            .map_err(|e| StoreError::Object(format!("starting the object store's runtime: {e}")))?;
        Ok(Files::Object(Box::new(ObjectFiles {
            store: Arc::new(store),
            prefix,
            rt: Some(rt),
            presign: settings.presign,
        })))
    }

    /// Writes a file whole (locally: atomically; S3: one PUT, or a multipart upload for large ones).
    ///
    /// # Errors
    /// [`StoreError`] when it cannot be written.
    pub fn put(&self, key: &str, bytes: &[u8]) -> Result<(), StoreError> {
        match self {
            Files::Local(root) => write_atomic(&root.join(key), bytes),
            Files::Object(o) => {
                let (store, path) = (Arc::clone(&o.store), o.path(key));
                let data = bytes::Bytes::copy_from_slice(bytes);
                let k = key.to_owned();
                o.block(async move {
                    if data.len() < MULTIPART_BYTES {
                        store.put(&path, data.into()).await.map(|_| ()).map_err(|e| object_error(&k, e))
                    } else {
                        let upload = store.put_multipart(&path).await.map_err(|e| object_error(&k, e))?;
                        let mut w = object_store::WriteMultipart::new_with_chunk_size(upload, PART_BYTES);
                        w.write(&data);
                        w.finish().await.map(|_| ()).map_err(|e| object_error(&k, e))
                    }
                })?
            }
        }
    }

    /// Reads a file whole; `None` when it does not exist.
    ///
    /// # Errors
    /// [`StoreError`] when it exists but cannot be read.
    pub fn get(&self, key: &str) -> Result<Option<Vec<u8>>, StoreError> {
        match self {
            Files::Local(root) => {
                let path = root.join(key);
                match std::fs::read(&path) {
                    Ok(b) => Ok(Some(b)),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                    Err(source) => Err(StoreError::Io { path, source }),
                }
            }
            Files::Object(o) => {
                let (store, path, k) = (Arc::clone(&o.store), o.path(key), key.to_owned());
                o.block(async move {
                    match store.get(&path).await {
                        Ok(r) => r.bytes().await.map(|b| Some(b.to_vec())).map_err(|e| object_error(&k, e)),
                        Err(object_store::Error::NotFound { .. }) => Ok(None),
                        Err(e) => Err(object_error(&k, e)),
                    }
                })?
            }
        }
    }

    /// Removes a file (no error when it is missing).
    ///
    /// # Errors
    /// [`StoreError`] when it cannot be removed.
    pub fn delete(&self, key: &str) -> Result<(), StoreError> {
        match self {
            Files::Local(root) => match std::fs::remove_file(root.join(key)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    Err(StoreError::Io { path: root.join(key), source: e })
                }
                _ => Ok(()),
            },
            Files::Object(o) => {
                let (store, path, k) = (Arc::clone(&o.store), o.path(key), key.to_owned());
                o.block(async move {
                    match store.delete(&path).await {
                        Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
                        Err(e) => Err(object_error(&k, e)),
                    }
                })?
            }
        }
    }

    /// Removes every file under `dir` (a job's folder).
    pub fn delete_all(&self, dir: &str) {
        match self {
            Files::Local(root) => {
                let _ = std::fs::remove_dir_all(root.join(dir));
            }
            Files::Object(o) => {
                let store = Arc::clone(&o.store);
                let prefix = o.path(dir);
                let _ = o.block(async move {
                    let keys: Vec<_> =
                        store.list(Some(&prefix)).filter_map(|m| async { m.ok().map(|m| m.location) }).collect().await;
                    for k in keys {
                        let _ = store.delete(&k).await;
                    }
                });
            }
        }
    }

    /// A download: the bytes in chunks, or (S3 with presigning on) a URL to redirect to;
    /// `None` when the file does not exist.
    ///
    /// # Errors
    /// [`StoreError`] when it exists but cannot be read.
    pub async fn stream(&self, key: &str) -> Result<Option<Download>, StoreError> {
        match self {
            Files::Local(root) => {
                let path = root.join(key);
                match tokio::fs::read(&path).await {
                    Ok(b) => Ok(Some(Download::Bytes(b))),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                    Err(source) => Err(StoreError::Io { path, source }),
                }
            }
            Files::Object(o) => {
                let (store, path, k) = (Arc::clone(&o.store), o.path(key), key.to_owned());
                if let Some(ttl) = o.presign {
                    use object_store::signer::Signer;
                    let head = {
                        let (store, path) = (Arc::clone(&store), path.clone());
                        o.spawn(async move { store.head(&path).await })?
                    };
                    match head.await.map_err(|e| object_error(&k, e))? {
                        Err(object_store::Error::NotFound { .. }) => return Ok(None),
                        Err(e) => return Err(object_error(&k, e)),
                        Ok(_) => {}
                    }
                    let url = o
                        .spawn(async move { store.signed_url(object_store::signer::Method::GET, &path, ttl).await })?
                        .await
                        .map_err(|e| object_error(&k, e))?
                        .map_err(|e| object_error(&k, e))?;
                    return Ok(Some(Download::Redirect(url.to_string())));
                }
                // The chunks are read on the store's runtime and passed through a channel, so
                // the response body can be polled from the server's runtime.
                let (tx, rx) = tokio::sync::mpsc::channel::<Result<bytes::Bytes, std::io::Error>>(4);
                let (first_tx, first_rx) = tokio::sync::oneshot::channel();
                o.spawn(async move {
                    match store.get(&path).await {
                        Err(object_store::Error::NotFound { .. }) => {
                            let _ = first_tx.send(Ok(false));
                        }
                        Err(e) => {
                            let _ = first_tx.send(Err(object_error(&k, e)));
                        }
                        Ok(r) => {
                            let _ = first_tx.send(Ok(true));
                            let mut s = r.into_stream();
                            while let Some(chunk) = s.next().await {
                                let chunk = chunk.map_err(std::io::Error::other);
                                let stop = chunk.is_err();
                                if tx.send(chunk).await.is_err() || stop {
                                    break;
                                }
                            }
                        }
                    }
                })?;
                match first_rx.await.map_err(|_| StoreError::Object("the download stopped".to_owned()))? {
                    Ok(true) => Ok(Some(Download::Stream(tokio_stream(rx)))),
                    Ok(false) => Ok(None),
                    Err(e) => Err(e),
                }
            }
        }
    }
}

fn tokio_stream(mut rx: tokio::sync::mpsc::Receiver<Result<bytes::Bytes, std::io::Error>>) -> ByteStream {
    futures_util::stream::poll_fn(move |cx| rx.poll_recv(cx)).boxed()
}

/// How a download is answered.
pub enum Download {
    Bytes(Vec<u8>),
    Stream(ByteStream),
    Redirect(String),
}
