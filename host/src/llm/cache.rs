//! An opt-in on-disk response cache around any [`LlmBackend`].
//!
//! A reply is keyed by (model, prompt, sample index, temperature, max
//! tokens), the model being the inner backend's [`LlmBackend::name`]. Sample
//! `k` of a prompt therefore always comes back as the same text, which makes
//! a run against a real LLM repeatable and lets tests replay it offline.
//!
//! One JSON file per reply, named by a 128-bit FNV-1a hash of the key, holding
//! the full key beside the text: a file whose key differs (a hash
//! collision), that does not parse, or that cannot be read is a miss and is
//! overwritten, never a panic. Only texts are cached, never faults. Files are
//! written to a temporary name and renamed, so a crash leaves no half file
//! under a real name.

use super::{LlmAnswer, LlmBackend, LlmCycle, LlmFault, LlmRequest};
use serde::{Deserialize, Serialize};
use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Version of the file format; files of another version are misses.
const FORMAT_VERSION: u32 = 1;

/// Counters of one [`CachedBackend`], since it was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CacheStats {
    /// Answers served from the cache.
    pub hits: u64,
    /// Answers asked of the inner backend.
    pub misses: u64,
    /// Cache files that existed but were unreadable, corrupt or for another
    /// key (each also a miss).
    pub unreadable: u64,
    /// Answers that could not be written to the cache.
    pub write_failures: u64,
}

/// A backend whose successful answers are kept on disk under a directory.
#[derive(Debug)]
pub struct CachedBackend<B: LlmBackend> {
    inner: B,
    dir: PathBuf,
    stats: CacheStats,
}

impl<B: LlmBackend> CachedBackend<B> {
    /// Wraps `inner`, keeping answers under `dir` (created when missing).
    ///
    /// # Errors
    /// When `dir` cannot be created.
    pub fn new(inner: B, dir: impl Into<PathBuf>) -> io::Result<Self> {
        let dir = dir.into();
        fs::create_dir_all(&dir)?;
        Ok(CachedBackend {
            inner,
            dir,
            stats: CacheStats::default(),
        })
    }

    /// The cache directory.
    #[must_use]
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Hit and miss counters.
    #[must_use]
    pub fn stats(&self) -> CacheStats {
        self.stats
    }

    /// The wrapped backend.
    #[must_use]
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped backend, mutably.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }

    /// Unwraps the backend.
    #[must_use]
    pub fn into_inner(self) -> B {
        self.inner
    }

    fn lookup(&mut self, key: &Key<'_>) -> Option<String> {
        let bytes = match fs::read(self.path(key)) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return None,
            Err(_) => {
                self.stats.unreadable += 1;
                return None;
            }
        };
        match serde_json::from_slice::<Record>(&bytes) {
            Ok(record) if record.version == FORMAT_VERSION && record.key() == *key => {
                Some(record.text)
            }
            _ => {
                self.stats.unreadable += 1;
                None
            }
        }
    }

    fn store(&mut self, key: &Key<'_>, text: &str) {
        let record = Record {
            version: FORMAT_VERSION,
            model: key.model.to_owned(),
            prompt: key.prompt.to_owned(),
            sample: key.sample,
            temperature_bits: key.temperature_bits,
            max_tokens: key.max_tokens,
            text: text.to_owned(),
        };
        let path = self.path(key);
        let temporary = path.with_extension(format!("tmp{}", std::process::id()));
        let written = serde_json::to_vec_pretty(&record)
            .map_err(io::Error::other)
            .and_then(|bytes| fs::write(&temporary, bytes))
            .and_then(|()| fs::rename(&temporary, &path));
        if written.is_err() {
            self.stats.write_failures += 1;
            // Best effort: a leftover temporary file is harmless but untidy.
            let _ = fs::remove_file(&temporary);
        }
    }

    fn path(&self, key: &Key<'_>) -> PathBuf {
        self.dir.join(format!("{:032x}.json", key.hash()))
    }
}

impl<B: LlmBackend> LlmBackend for CachedBackend<B> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn limit_hint(&self, fault: &LlmFault) -> Option<String> {
        self.inner.limit_hint(fault)
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let started = Instant::now();
        let model = self.inner.name();
        let key = |sample: usize| Key {
            model: &model,
            prompt: request.prompt,
            sample,
            temperature_bits: request.temperature.to_bits(),
            max_tokens: request.max_tokens,
        };
        let mut answers: Vec<Option<LlmAnswer>> = (0..request.samples)
            .map(|sample| {
                let looked_up = Instant::now();
                self.lookup(&key(sample)).map(|text| LlmAnswer {
                    text: Ok(text),
                    latency: looked_up.elapsed(),
                    attempts: 0,
                    cached: true,
                })
            })
            .collect();
        let missing: Vec<usize> = answers
            .iter()
            .enumerate()
            .filter(|(_, a)| a.is_none())
            .map(|(k, _)| k)
            .collect();
        self.stats.hits += (request.samples - missing.len()) as u64;
        self.stats.misses += missing.len() as u64;
        let (mut faults, mut deadline_missed) = (Vec::new(), false);
        if !missing.is_empty() {
            let cycle = self.inner.query(&LlmRequest {
                samples: missing.len(),
                ..*request
            });
            faults = cycle.faults;
            deadline_missed = cycle.deadline_missed;
            let mut inner_answers = cycle.answers.into_iter();
            for &sample in &missing {
                let answer = inner_answers.next().unwrap_or_else(|| {
                    let fault =
                        LlmFault::Setup("the backend returned fewer answers than asked".into());
                    faults.push(fault.clone());
                    LlmAnswer::failed(fault, started.elapsed(), 0)
                });
                if let Ok(text) = &answer.text {
                    self.store(&key(sample), text);
                }
                if let Some(slot) = answers.get_mut(sample) {
                    *slot = Some(answer);
                }
            }
        }
        LlmCycle {
            answers: answers.into_iter().flatten().collect(),
            elapsed: started.elapsed(),
            deadline_missed,
            faults,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Key<'a> {
    model: &'a str,
    prompt: &'a str,
    sample: usize,
    temperature_bits: u32,
    max_tokens: u32,
}

impl Key<'_> {
    /// FNV-1a, 128 bits, over the length-prefixed fields: stable across
    /// platforms and Rust versions, unlike `std`'s hasher.
    fn hash(&self) -> u128 {
        const OFFSET: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
        const PRIME: u128 = 0x0000_0000_0100_0000_0000_0000_0000_013b;
        let mut hash = OFFSET;
        let mut feed = |bytes: &[u8]| {
            for &b in bytes {
                hash ^= u128::from(b);
                hash = hash.wrapping_mul(PRIME);
            }
        };
        for text in [self.model, self.prompt] {
            feed(&(text.len() as u64).to_le_bytes());
            feed(text.as_bytes());
        }
        feed(&(self.sample as u64).to_le_bytes());
        feed(&self.temperature_bits.to_le_bytes());
        feed(&self.max_tokens.to_le_bytes());
        hash
    }
}

#[derive(Serialize, Deserialize)]
struct Record {
    version: u32,
    model: String,
    prompt: String,
    sample: usize,
    /// `f32::to_bits` of the temperature: exact, and NaN-safe.
    temperature_bits: u32,
    max_tokens: u32,
    text: String,
}

impl Record {
    fn key(&self) -> Key<'_> {
        Key {
            model: &self.model,
            prompt: &self.prompt,
            sample: self.sample,
            temperature_bits: self.temperature_bits,
            max_tokens: self.max_tokens,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctrail_core::observation::Observation;
    use std::time::Duration;

    /// Answers `"{prompt}#{call}.{sample}"`, or a fault for the samples
    /// listed in `fail`.
    struct Counting {
        calls: u32,
        asked: Vec<usize>,
        fail: Vec<usize>,
    }

    impl LlmBackend for Counting {
        fn name(&self) -> String {
            "counting".into()
        }

        fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
            self.calls += 1;
            self.asked.push(request.samples);
            let answers = (0..request.samples)
                .map(|k| LlmAnswer {
                    text: if self.fail.contains(&k) {
                        Err(LlmFault::Timeout)
                    } else {
                        Ok(format!("{}#{}.{k}", request.prompt, self.calls))
                    },
                    latency: Duration::from_millis(5),
                    attempts: 1,
                    cached: false,
                })
                .collect();
            LlmCycle {
                answers,
                elapsed: Duration::from_millis(5),
                deadline_missed: false,
                faults: Vec::new(),
            }
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ctrail-cache-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    fn request<'a>(
        prompt: &'a str,
        samples: usize,
        temperature: f32,
        obs: &'a Observation,
    ) -> LlmRequest<'a> {
        LlmRequest {
            prompt,
            samples,
            temperature,
            max_tokens: 64,
            cycle: 0,
            observation: obs,
        }
    }

    fn texts(cycle: &LlmCycle) -> Vec<String> {
        cycle
            .answers
            .iter()
            .map(|a| a.text.clone().unwrap())
            .collect()
    }

    #[test]
    fn a_second_query_is_served_from_disk() {
        let dir = temp_dir("hit");
        let obs = Observation::default();
        let mut cached = CachedBackend::new(
            Counting {
                calls: 0,
                asked: vec![],
                fail: vec![],
            },
            &dir,
        )
        .unwrap();
        let first = cached.query(&request("p", 3, 0.7, &obs));
        assert!(first.answers.iter().all(|a| !a.cached));
        let second = cached.query(&request("p", 3, 0.7, &obs));
        assert_eq!(second.answers.len(), 3);
        assert!(second.answers.iter().all(|a| a.cached && a.attempts == 0));
        assert_eq!(texts(&first), texts(&second));
        assert_eq!(cached.inner().calls, 1);
        assert_eq!(
            cached.stats(),
            CacheStats {
                hits: 3,
                misses: 3,
                unreadable: 0,
                write_failures: 0
            }
        );

        // Another temperature, prompt or a further sample is another key.
        let _ = cached.query(&request("p", 3, 0.2, &obs));
        let _ = cached.query(&request("q", 3, 0.7, &obs));
        let more = cached.query(&request("p", 5, 0.7, &obs));
        assert_eq!(cached.inner().asked, vec![3, 3, 3, 2]);
        assert_eq!(texts(&more)[..3], texts(&first)[..]);
        assert!(more.answers[3..].iter().all(|a| !a.cached));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn corrupt_files_are_misses_and_get_rewritten() {
        let dir = temp_dir("corrupt");
        let obs = Observation::default();
        let mut cached = CachedBackend::new(
            Counting {
                calls: 0,
                asked: vec![],
                fail: vec![],
            },
            &dir,
        )
        .unwrap();
        let _ = cached.query(&request("p", 2, 0.7, &obs));
        let mut files: Vec<PathBuf> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert_eq!(files.len(), 2);
        let whole = fs::read(&files[0]).unwrap();
        fs::write(&files[0], &whole[..whole.len() / 2]).unwrap();
        fs::write(&files[1], b"\xff\xfe not json").unwrap();
        let again = cached.query(&request("p", 2, 0.7, &obs));
        assert!(again.answers.iter().all(|a| !a.cached));
        assert_eq!(cached.stats().unreadable, 2);
        let third = cached.query(&request("p", 2, 0.7, &obs));
        assert!(third.answers.iter().all(|a| a.cached));
        assert_eq!(texts(&third), texts(&again));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn faults_are_not_cached() {
        let dir = temp_dir("faults");
        let obs = Observation::default();
        let mut cached = CachedBackend::new(
            Counting {
                calls: 0,
                asked: vec![],
                fail: vec![1],
            },
            &dir,
        )
        .unwrap();
        let first = cached.query(&request("p", 3, 0.7, &obs));
        assert_eq!(first.answers[1].text, Err(LlmFault::Timeout));
        cached.inner_mut().fail.clear();
        let second = cached.query(&request("p", 3, 0.7, &obs));
        let flags: Vec<bool> = second.answers.iter().map(|a| a.cached).collect();
        assert_eq!(flags, vec![true, false, true]);
        assert!(second.answers[1].text.is_ok());
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_key_hash_is_stable() {
        let key = Key {
            model: "m",
            prompt: "p",
            sample: 0,
            temperature_bits: 0.7f32.to_bits(),
            max_tokens: 64,
        };
        assert_eq!(key.hash(), key.hash());
        assert_ne!(key.hash(), Key { sample: 1, ..key }.hash());
        assert_ne!(
            Key {
                model: "ab",
                prompt: "c",
                ..key
            }
            .hash(),
            Key {
                model: "a",
                prompt: "bc",
                ..key
            }
            .hash()
        );
    }
}
