//! The load generators of the HTTP benchmark: closed-loop keep-alive clients, the bare SQLite
//! query set of `Store::current_coefficients`, and the overload (idle and slow connections).

use std::collections::BTreeMap;
use std::future::Future;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions};
use strapcal::storage::populated_serial;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_util::sync::CancellationToken;

/// splitmix64, seeded per worker.
#[derive(Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x1234_5678)
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0 … n − 1.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

/// Latencies and outcomes of one phase.
#[derive(Clone, Default)]
pub struct Stats {
    latencies: Vec<Duration>,
    /// "200", "404", "timeout", "error", … → count.
    statuses: BTreeMap<String, u64>,
    elapsed: Duration,
}

impl Stats {
    fn record(&mut self, latency: Duration, outcome: String) {
        self.latencies.push(latency);
        *self.statuses.entry(outcome).or_default() += 1;
    }

    fn merge(&mut self, other: Stats) {
        self.latencies.extend(other.latencies);
        for (k, v) in other.statuses {
            *self.statuses.entry(k).or_default() += v;
        }
        self.elapsed = self.elapsed.max(other.elapsed);
    }

    fn sorted(mut self) -> Self {
        self.latencies.sort_unstable();
        self
    }

    /// Requests made (answered or failed).
    pub fn count(&self) -> usize {
        self.latencies.len()
    }

    /// Requests per second over the phase.
    pub fn throughput(&self) -> f64 {
        self.count() as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }

    fn quantile(&self, q: f64) -> Option<Duration> {
        let n = self.latencies.len();
        (n > 0).then(|| self.latencies[((n as f64 * q).ceil() as usize).clamp(1, n) - 1])
    }

    pub fn p50(&self) -> Option<Duration> {
        self.quantile(0.50)
    }

    pub fn p99(&self) -> Option<Duration> {
        self.quantile(0.99)
    }

    /// Responses that were not 2xx, and requests that failed.
    pub fn not_ok(&self) -> u64 {
        self.statuses
            .iter()
            .filter(|(k, _)| !k.starts_with('2'))
            .map(|(_, v)| v)
            .sum()
    }

    /// Responses with a 5xx status other than 503 (a 503 + `Retry-After` is the server's
    /// intended answer to overload, counted by [`Stats::shed`]).
    pub fn server_errors(&self) -> u64 {
        self.statuses
            .iter()
            .filter(|(k, _)| k.starts_with('5') && k.as_str() != "503")
            .map(|(_, v)| v)
            .sum()
    }

    /// Responses with status 503 (shed under overload).
    pub fn shed(&self) -> u64 {
        self.statuses
            .iter()
            .filter(|(k, _)| k.as_str() == "503")
            .map(|(_, v)| v)
            .sum()
    }

    /// "200×1234 404×2", with 5xx in capitals.
    pub fn statuses(&self) -> String {
        let parts: Vec<String> = self
            .statuses
            .iter()
            .map(|(k, v)| match k.starts_with('5') {
                true => format!("**{k}×{v}**"),
                false => format!("{k}×{v}"),
            })
            .collect();
        parts.join(" ")
    }

    pub fn summary(&self) -> String {
        let ms = |d: Option<Duration>| d.map_or(f64::NAN, |d| d.as_secs_f64() * 1e3);
        format!(
            "{} requests, {:.0}/s, p50 {:.3} ms, p99 {:.3} ms, {}",
            self.count(),
            self.throughput(),
            ms(self.p50()),
            ms(self.p99()),
            self.statuses()
        )
    }
}

/// A keep-alive HTTP/1.1 client (one connection reused).
fn client(timeout: Duration) -> reqwest::Client {
    reqwest::Client::builder()
        .pool_max_idle_per_host(1)
        .tcp_nodelay(true)
        .timeout(timeout)
        .build()
        .expect("HTTP client")
}

/// One GET, the body read to the end.
async fn get(client: &reqwest::Client, url: &str) -> (Duration, String) {
    let start = Instant::now();
    let outcome = match client.get(url).send().await {
        Ok(response) => {
            let status = response.status().as_u16().to_string();
            match response.bytes().await {
                Ok(_) => status,
                Err(e) if e.is_timeout() => "timeout".to_owned(),
                Err(_) => format!("{status}+body error"),
            }
        }
        Err(e) if e.is_timeout() => "timeout".to_owned(),
        Err(e) if e.is_connect() => "connect error".to_owned(),
        Err(_) => "error".to_owned(),
    };
    (start.elapsed(), outcome)
}

/// `concurrency` workers, each with its own client, each sending its next request when the
/// last one is answered, for `duration`.
pub async fn closed_loop<F>(
    concurrency: usize,
    duration: Duration,
    timeout: Duration,
    url: F,
) -> Stats
where
    F: FnMut(&mut Rng) -> String + Clone + Send + 'static,
{
    let start = Instant::now();
    let deadline = start + duration;
    let mut workers = tokio::task::JoinSet::new();
    for worker in 0..concurrency {
        let mut url = url.clone();
        workers.spawn(async move {
            let client = client(timeout);
            let mut rng = Rng::new(worker as u64 + 1);
            let mut stats = Stats::default();
            while Instant::now() < deadline {
                let target = url(&mut rng);
                let (latency, outcome) = get(&client, &target).await;
                stats.record(latency, outcome);
            }
            stats
        });
    }
    let mut all = Stats::default();
    while let Some(stats) = workers.join_next().await {
        all.merge(stats.expect("worker"));
    }
    all.elapsed = start.elapsed();
    all.sorted()
}

/// Requests at a fixed `rate` (per second) for `duration`, spread over `workers` clients
/// (worker k sends requests k, k + workers, …). Latency counts from the scheduled send time,
/// so a stalled server shows up in it (no coordinated omission).
pub async fn open_loop<F>(
    rate: f64,
    workers: usize,
    duration: Duration,
    timeout: Duration,
    url: F,
) -> Stats
where
    F: FnMut(&mut Rng) -> String + Clone + Send + 'static,
{
    let start = Instant::now() + Duration::from_millis(50);
    let total = (rate * duration.as_secs_f64()) as usize;
    let mut tasks = tokio::task::JoinSet::new();
    for worker in 0..workers {
        let mut url = url.clone();
        tasks.spawn(async move {
            let client = client(timeout);
            let mut rng = Rng::new(500 + worker as u64);
            let mut stats = Stats::default();
            for i in (worker..total).step_by(workers) {
                let scheduled = start + Duration::from_secs_f64(i as f64 / rate);
                tokio::time::sleep_until(scheduled.into()).await;
                let target = url(&mut rng);
                let (_, outcome) = get(&client, &target).await;
                stats.record(scheduled.elapsed(), outcome);
            }
            stats
        });
    }
    let mut all = Stats::default();
    while let Some(stats) = tasks.join_next().await {
        all.merge(stats.expect("worker"));
    }
    all.elapsed = start.elapsed();
    all.sorted()
}

/// Waits (up to `limit`) until a request of `url` is answered within 50 ms again, as after a
/// timed-out heavy request whose work the server may still be finishing; returns the wait.
pub async fn settle<F>(timeout: Duration, limit: Duration, mut url: F) -> Duration
where
    F: FnMut(&mut Rng) -> String,
{
    let start = Instant::now();
    let client = client(timeout);
    let mut rng = Rng::new(7);
    while start.elapsed() < limit {
        let (latency, outcome) = get(&client, &url(&mut rng)).await;
        if outcome.starts_with('2') && latency < Duration::from_millis(50) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    start.elapsed()
}

/// What one probe request gave.
pub enum Outcome {
    /// A status (or a client-side failure text) and the latency.
    Status(String, Duration),
    /// No answer within the timeout.
    Failed(Duration),
}

/// A single request, timed.
pub struct Probe {
    pub outcome: Outcome,
}

impl Probe {
    pub fn stats(&self) -> Stats {
        let mut stats = Stats::default();
        match &self.outcome {
            Outcome::Status(status, latency) => {
                stats.record(*latency, status.clone());
                stats.elapsed = *latency;
            }
            Outcome::Failed(latency) => {
                stats.record(*latency, "timeout".into());
                stats.elapsed = *latency;
            }
        }
        stats
    }
}

/// One request with a fresh client.
pub async fn probe<F>(timeout: Duration, mut url: F) -> Probe
where
    F: FnMut(&mut Rng) -> String,
{
    let target = url(&mut Rng::new(99));
    let (latency, outcome) = get(&client(timeout), &target).await;
    Probe {
        outcome: match outcome.as_str() {
            "timeout" => Outcome::Failed(latency),
            _ => Outcome::Status(outcome, latency),
        },
    }
}

/// A pool on `db` like the store's (WAL, foreign keys, 5 s busy timeout, 8 connections).
async fn bare_pool(db: &Path) -> anyhow::Result<SqlitePool> {
    let options = SqliteConnectOptions::new()
        .filename(db)
        .journal_mode(SqliteJournalMode::Wal)
        .foreign_keys(true)
        .busy_timeout(Duration::from_secs(5));
    Ok(SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(options)
        .await?)
}

/// The statements `Store::current_coefficients` runs for `serial`, in its one transaction
/// (src/storage/read.rs and nvm.rs): the channel set, the current sensor sets, the channel
/// coefficients, the latest NVM state and the current set's values. Rows are fetched, not
/// decoded.
async fn query_set(pool: &SqlitePool, serial: &str) -> Result<(), sqlx::Error> {
    use sqlx::Row;
    let mut tx = pool.begin().await?;
    let set = sqlx::query(
        "SELECT cs.id AS set_id, cs.serial, cs.run_id, r.ended_at AS calibrated_at
         FROM current_coefficients cc
         JOIN coefficient_sets cs ON cs.id = cc.set_id
         JOIN runs r ON r.id = cs.run_id
         WHERE cc.serial = ? AND cc.kind = ?",
    )
    .bind(serial)
    .bind("channel")
    .fetch_optional(&mut *tx)
    .await?;
    sqlx::query(
        "SELECT s.id AS set_id, s.kind, s.run_id, r.ended_at AS calibrated_at, s.estimate
         FROM sensor_sets s JOIN runs r ON r.id = s.run_id
         JOIN current_sensor_sets c ON c.set_id = s.id
         WHERE c.serial = ? ORDER BY s.kind",
    )
    .bind(serial)
    .fetch_all(&mut *tx)
    .await?;
    if let Some(set) = set {
        let set_id: i64 = set.try_get("set_id")?;
        sqlx::query(
            "SELECT o.channel_index AS \"index\", o.channel_name AS name,
                    o.value AS offset_v, o.u AS offset_u_v, g.value AS gain, g.u AS gain_u
             FROM coefficients o
             JOIN coefficients g ON g.set_id = o.set_id AND g.channel_index = o.channel_index
                                AND g.coefficient = 'gain'
             WHERE o.set_id = ? AND o.coefficient = 'offset'
             ORDER BY o.channel_index",
        )
        .bind(set_id)
        .fetch_all(&mut *tx)
        .await?;
    }
    let latest = sqlx::query(
        "SELECT id, nvm_state, nvm_contents FROM runs
         WHERE serial = ? AND nvm_state IS NOT NULL
         ORDER BY started_at DESC, id DESC LIMIT 1",
    )
    .bind(serial)
    .fetch_optional(&mut *tx)
    .await?;
    if latest.is_some() {
        sqlx::query(
            "SELECT cs.run_id, o.channel_index, o.value AS offset_v, g.value AS gain
             FROM current_coefficients cc
             JOIN coefficient_sets cs ON cs.id = cc.set_id
             JOIN coefficients o ON o.set_id = cs.id AND o.coefficient = 'offset'
             JOIN coefficients g ON g.set_id = cs.id AND g.channel_index = o.channel_index
                                AND g.coefficient = 'gain'
             WHERE cc.serial = ? AND cc.kind = 'channel'
             ORDER BY o.channel_index",
        )
        .bind(serial)
        .fetch_all(&mut *tx)
        .await?;
    }
    tx.commit().await
}

/// The bare query set for random serials SIM-0000001 … `last`, one at a time.
pub async fn bare_query_set(db: &Path, duration: Duration, last: u64) -> anyhow::Result<Stats> {
    bare_query_set_concurrent(db, duration, last, 1).await
}

/// The bare query set from `concurrency` tasks sharing one pool.
pub async fn bare_query_set_concurrent(
    db: &Path,
    duration: Duration,
    last: u64,
    concurrency: usize,
) -> anyhow::Result<Stats> {
    let pool = bare_pool(db).await?;
    // Warm-up: open the connections, as the server's pool already is.
    for i in 0..64 {
        query_set(&pool, &populated_serial(i % last + 1)).await?;
    }
    let start = Instant::now();
    let deadline = start + duration;
    let mut workers = tokio::task::JoinSet::new();
    for worker in 0..concurrency {
        let pool = pool.clone();
        workers.spawn(async move {
            let mut rng = Rng::new(1000 + worker as u64);
            let mut stats = Stats::default();
            while Instant::now() < deadline {
                let serial = populated_serial(rng.below(last) + 1);
                let t = Instant::now();
                let outcome = match query_set(&pool, &serial).await {
                    Ok(()) => "200".to_owned(),
                    Err(_) => "sql error".to_owned(),
                };
                stats.record(t.elapsed(), outcome);
            }
            stats
        });
    }
    let mut all = Stats::default();
    while let Some(stats) = workers.join_next().await {
        all.merge(stats?);
    }
    all.elapsed = start.elapsed();
    pool.close().await;
    Ok(all.sorted())
}

/// Status code of a raw HTTP/1.1 response that starts `head`.
fn status_of(head: &[u8]) -> String {
    let text = String::from_utf8_lossy(head);
    text.split_whitespace()
        .nth(1)
        .filter(|s| s.len() == 3)
        .unwrap_or("garbled")
        .to_owned()
}

/// One slow client: sends a request's head one byte every 100 ms, reads the answer, again,
/// until `stop`. Counts what it saw in `seen`.
async fn slow_client(
    address: SocketAddr,
    stop: CancellationToken,
    seen: Arc<std::sync::Mutex<BTreeMap<String, u64>>>,
) {
    let request = format!(
        "GET /api/devices/{}/coefficients HTTP/1.1\r\nHost: {address}\r\nUser-Agent: slow\r\n\r\n",
        populated_serial(1)
    );
    let note = |what: String| *seen.lock().unwrap().entry(what).or_default() += 1;
    while !stop.is_cancelled() {
        let Ok(mut stream) = TcpStream::connect(address).await else {
            note("connect error".into());
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        };
        let mut closed = false;
        for byte in request.as_bytes() {
            tokio::select! {
                _ = stop.cancelled() => return,
                _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            }
            if stream.write_all(std::slice::from_ref(byte)).await.is_err() {
                note("closed by the server while sending".into());
                closed = true;
                break;
            }
        }
        if closed {
            continue;
        }
        let mut head = vec![0u8; 4096];
        tokio::select! {
            _ = stop.cancelled() => return,
            read = stream.read(&mut head) => match read {
                Ok(n) if n > 0 => note(status_of(&head[..n])),
                _ => note("closed by the server before answering".into()),
            },
        }
    }
}

/// Holds `idle` idle connections and `slow` slow clients on `address` while `measure` runs;
/// returns its result and a description of what the held connections saw.
pub async fn hold_overload<F, Fut>(
    address: SocketAddr,
    idle: usize,
    slow: usize,
    measure: F,
) -> (Stats, String)
where
    F: FnOnce() -> Fut,
    Fut: Future<Output = Stats>,
{
    let stop = CancellationToken::new();
    let mut held = tokio::task::JoinSet::new();
    let idle_closed = Arc::new(AtomicU64::new(0));
    let idle_answers = Arc::new(std::sync::Mutex::new(BTreeMap::<String, u64>::new()));
    let mut opened = 0;
    for chunk in 0..idle.div_ceil(100) {
        let mut connecting = tokio::task::JoinSet::new();
        for _ in (chunk * 100)..idle.min((chunk + 1) * 100) {
            connecting.spawn(TcpStream::connect(address));
        }
        while let Some(stream) = connecting.join_next().await {
            let Ok(Ok(mut stream)) = stream else { continue };
            opened += 1;
            let (stop, closed, answers) = (stop.clone(), idle_closed.clone(), idle_answers.clone());
            held.spawn(async move {
                let mut buf = [0u8; 1024];
                tokio::select! {
                    _ = stop.cancelled() => {}
                    read = stream.read(&mut buf) => {
                        closed.fetch_add(1, Ordering::Relaxed);
                        if let Ok(n @ 1..) = read {
                            *answers.lock().unwrap().entry(status_of(&buf[..n])).or_default() += 1;
                        }
                    }
                }
            });
        }
    }
    let slow_seen = Arc::new(std::sync::Mutex::new(BTreeMap::<String, u64>::new()));
    for _ in 0..slow {
        held.spawn(slow_client(address, stop.clone(), slow_seen.clone()));
    }
    // Let every slow client connect and start dribbling.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let stats = measure().await;
    stop.cancel();
    while held.join_next().await.is_some() {}
    let slow_seen = slow_seen.lock().unwrap().clone();
    let idle_answers = idle_answers.lock().unwrap().clone();
    let description = format!(
        "{opened} of {idle} idle connections opened, {} of them closed by the server during the \
         phase (answers sent on them: {idle_answers:?}); {slow} slow clients saw {slow_seen:?}",
        idle_closed.load(Ordering::Relaxed),
    );
    (stats, description)
}
