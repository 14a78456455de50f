//! Checkpoints and model files: the whole training state (or just a network), in one
//! versioned, checksummed envelope, written atomically; the newest few are kept and an
//! invalid one is skipped with a warning rather than trusted.
//!
//! Envelope: magic `AIRSEPCK`, format version (u32 LE), kind (u8), payload length
//! (u64 LE), CRC-32 of the payload (u32 LE), then the bincode payload.

mod dir;
mod model;

pub use dir::CheckpointDir;
pub use model::{
    LoadedPolicy, ModelFile, ModelFileV2, load_policy, load_policy_net, load_policy_with_levers,
};

use std::fs;
use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;
use thiserror::Error;

const MAGIC: &[u8; 8] = b"AIRSEPCK";
/// Version of the envelope and payload layout; bump on any change to `TrainState`.
/// Version 3: `SimConfig` gained `obs_layout` and `reward.k_workload` (in `TrainState`).
/// Version 4: replay stores n-step horizons and priorities; `DqnConfig` gained the
/// dueling, n-step and prioritised-replay settings; `sim.exit_shield`, `train.exit_shield`.
/// Version 5: `TrainConfig` gained `learner_threads` and `kernel`.
/// Version 6: `DqnConfig` gained `encoder` and `encoder_sizes`; `SimConfig::obs_layout`
/// the knn layouts; `TrainConfig` gained the levers (`residual`, `shield`,
/// `shield_horizon_s`, `reward_per_hour`, `curriculum`, `curriculum_steps`); `ModelFile`
/// gained `levers`.
/// Version 7: `TrainConfig` gained `residual_correction_cost`, `los_entry_penalty` (and `residual` the value
/// `mvp_bs`, appended, so the levers of a version-6 model file decode unchanged);
/// `EpisodeInFlight` gained `commands`; `SimConfig` gained `mvp_bs_margin`.
pub const FORMAT_VERSION: u32 = 7;
/// The oldest version whose `ModelFile` payload this build still reads: versions 2 to 5
/// are read as `ModelFileV2` (no levers), so shipped models of version 2 stay usable.
pub const OLDEST_MODEL_VERSION: u32 = 2;
const HEADER_LEN: usize = 8 + 4 + 1 + 8 + 4;

/// What an envelope holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// A full training state (`TrainState`).
    Train = 1,
    /// A network for evaluation only (`ModelFile`).
    Model = 2,
}

impl Kind {
    /// The kind in words, for messages.
    pub fn describe(self) -> &'static str {
        match self {
            Kind::Train => "a training checkpoint",
            Kind::Model => "a model file",
        }
    }
}

fn kind_name(byte: u8) -> String {
    match byte {
        1 => Kind::Train.describe().to_string(),
        2 => Kind::Model.describe().to_string(),
        other => format!("an unknown kind of file (kind byte {other})"),
    }
}

/// Why a checkpoint cannot be used.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// The file could not be read or written. The cause is shown in the message and
    /// not chained as a `source`, so `{:#}` does not print it twice.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// Not an airsep checkpoint at all.
    #[error("{0}: not an airsep checkpoint (bad magic bytes)")]
    BadMagic(String),
    /// Written by another format version.
    #[error("{path}: checkpoint format version {found}, this build reads version {FORMAT_VERSION}")]
    Version {
        /// The file.
        path: String,
        /// The version found.
        found: u32,
    },
    /// Shorter than its header says: an interrupted write or a cut copy.
    #[error("{path}: truncated ({got} bytes, expected {expected})")]
    Truncated {
        /// The file.
        path: String,
        /// Bytes present.
        got: usize,
        /// Bytes the header announces.
        expected: usize,
    },
    /// Longer than its header says: something was appended or two files were joined.
    #[error("{path}: {extra} bytes too long ({got} bytes, the header announces {expected})")]
    TooLong {
        /// The file.
        path: String,
        /// Bytes present.
        got: usize,
        /// Bytes the header announces.
        expected: usize,
        /// Bytes beyond the announced length.
        extra: usize,
    },
    /// The payload does not match its checksum.
    #[error("{0}: checksum mismatch (the file is corrupted)")]
    Checksum(String),
    /// A different kind of file than asked for.
    #[error("{path}: holds {}, expected {}", kind_name(*found), expected.describe())]
    WrongKind {
        /// The file.
        path: String,
        /// Kind found.
        found: u8,
        /// Kind wanted.
        expected: Kind,
    },
    /// The payload does not decode.
    #[error("{path}: cannot decode: {message}")]
    Decode {
        /// The file.
        path: String,
        /// The decoder's message.
        message: String,
    },
}

fn bincode_cfg() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// The envelope bytes of `value`.
///
/// The payload is encoded straight after a header whose length and checksum are filled
/// in afterwards, so a checkpoint costs one copy of the state in memory, not two.
pub fn encode<T: Serialize>(kind: Kind, value: &T) -> Vec<u8> {
    // Sized first so the buffer is allocated once, at its final length.
    let mut size = bincode::enc::write::SizeWriter::default();
    bincode::serde::encode_into_writer(value, &mut size, bincode_cfg()).expect("state serialises");
    let mut out = Vec::with_capacity(HEADER_LEN + size.bytes_written);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.push(kind as u8);
    out.extend_from_slice(&[0u8; 8 + 4]);
    bincode::serde::encode_into_std_write(value, &mut out, bincode_cfg())
        .expect("state serialises");
    let payload_len = (out.len() - HEADER_LEN) as u64;
    let crc = crc32fast::hash(&out[HEADER_LEN..]);
    out[13..21].copy_from_slice(&payload_len.to_le_bytes());
    out[21..25].copy_from_slice(&crc.to_le_bytes());
    out
}

/// Checks envelope bytes (magic, version, kind, length, checksum) without decoding the
/// payload, and returns the payload; `origin` names the source in errors.
pub fn verify<'b>(bytes: &'b [u8], kind: Kind, origin: &str) -> Result<&'b [u8], CheckpointError> {
    let p = || origin.to_string();
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(CheckpointError::BadMagic(p()));
    }
    if bytes.len() < HEADER_LEN {
        return Err(CheckpointError::Truncated {
            path: p(),
            got: bytes.len(),
            expected: HEADER_LEN,
        });
    }
    // The kind first: a model file given where a checkpoint is expected (`export
    // --checkpoint models/...`) is that mistake, whatever version wrote it.
    if bytes[12] != kind as u8 {
        return Err(CheckpointError::WrongKind {
            path: p(),
            found: bytes[12],
            expected: kind,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    let readable = version == FORMAT_VERSION
        || (kind == Kind::Model && (OLDEST_MODEL_VERSION..FORMAT_VERSION).contains(&version));
    if !readable {
        return Err(CheckpointError::Version {
            path: p(),
            found: version,
        });
    }
    let len = usize::try_from(u64::from_le_bytes(
        bytes[13..21].try_into().expect("8 bytes"),
    ))
    .unwrap_or(usize::MAX);
    let crc = u32::from_le_bytes(bytes[21..25].try_into().expect("4 bytes"));
    let expected = HEADER_LEN.saturating_add(len);
    if bytes.len() > expected {
        return Err(CheckpointError::TooLong {
            path: p(),
            got: bytes.len(),
            expected,
            extra: bytes.len() - expected,
        });
    }
    if bytes.len() < expected {
        return Err(CheckpointError::Truncated {
            path: p(),
            got: bytes.len(),
            expected,
        });
    }
    let payload = &bytes[HEADER_LEN..];
    if crc32fast::hash(payload) != crc {
        return Err(CheckpointError::Checksum(p()));
    }
    Ok(payload)
}

/// Decodes envelope bytes; `origin` names the source in errors.
pub fn decode<T: DeserializeOwned>(
    bytes: &[u8],
    kind: Kind,
    origin: &str,
) -> Result<T, CheckpointError> {
    let p = || origin.to_string();
    let payload = verify(bytes, kind, origin)?;
    let (v, used) = bincode::serde::decode_from_slice(payload, bincode_cfg()).map_err(|e| {
        CheckpointError::Decode {
            path: p(),
            message: e.to_string(),
        }
    })?;
    if used != payload.len() {
        return Err(CheckpointError::Decode {
            path: p(),
            message: "trailing bytes".into(),
        });
    }
    Ok(v)
}

/// Writes `bytes` to `path` atomically (see [`crate::atomic_file::write_atomic`]), an
/// I/O failure reported as a [`CheckpointError`] naming the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    crate::atomic_file::write_atomic(path, bytes).map_err(|cause| CheckpointError::Io {
        path: path.display().to_string(),
        cause,
    })
}

/// Reads and decodes a file.
pub fn read<T: DeserializeOwned>(path: &Path, kind: Kind) -> Result<T, CheckpointError> {
    let bytes = fs::read(path).map_err(|cause| CheckpointError::Io {
        path: path.display().to_string(),
        cause,
    })?;
    decode(&bytes, kind, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::atomic_file::remove_stale_temporaries;
    use crate::nn::Mlp;
    use crate::obs::ObsLayout;
    use crate::run_config::RunConfig;
    use crate::training::{Learner, TrainState};
    use rand_chacha::ChaCha8Rng;
    use std::path::PathBuf;

    fn state() -> TrainState {
        state_of(RunConfig::default())
    }

    /// A state with replay prioritised, a dueling network and 3-step returns.
    fn state_with_levers() -> TrainState {
        let mut c = RunConfig::default();
        c.dqn.prioritized = true;
        c.dqn.dueling = true;
        c.dqn.n_step = 3;
        state_of(c)
    }

    fn state_of(mut c: RunConfig) -> TrainState {
        c.dqn.replay_capacity = 100;
        let mut l = Learner::new(c).unwrap();
        let o = vec![0.5f32; 35];
        for k in 0..30 {
            let t = crate::dqn::Transition {
                obs: &o,
                action: (k % 10) as u8,
                reward: -0.1 * k as f32,
                next_obs: &o,
                done: k % 7 == 0,
                horizon: 1 + (k % 3) as u8,
            };
            l.insert(&t, Some(0.1 * k as f32)).unwrap();
        }
        l.state
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("airsep-ckpt-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn round_trip_is_exact() {
        for s in [state(), state_with_levers()] {
            let back: TrainState = decode(&encode(Kind::Train, &s), Kind::Train, "mem").unwrap();
            assert_eq!(back.agent.online().params(), s.agent.online().params());
            assert_eq!(back.replay, s.replay);
            assert_eq!(back.explore_rng, s.explore_rng);
            assert_eq!(back.config, s.config);
            assert_eq!(
                back.agent.policy_net().unwrap().sizes(),
                s.config.layer_sizes().as_slice()
            );
        }
        let s = state_with_levers();
        assert!(s.replay.is_prioritized());
        assert_eq!(s.agent.online().sizes(), [35, 64, 64, 128, 11]);
        assert_eq!(s.agent.policy_net().unwrap().sizes(), [35, 64, 64, 128, 10]);
    }

    #[test]
    fn damaged_files_are_refused_with_their_reason() {
        let good = encode(Kind::Train, &state());
        let check = |bytes: &[u8], want: &str| {
            let e = decode::<TrainState>(bytes, Kind::Train, "f.bin")
                .unwrap_err()
                .to_string();
            assert!(e.contains("f.bin") && e.contains(want), "{e}");
        };
        check(&good[..good.len() - 10], "truncated");
        check(&good[..5], "not an airsep checkpoint");
        let mut flip = good.clone();
        let mid = flip.len() / 2;
        flip[mid] ^= 0x40;
        check(&flip, "checksum");
        let mut ver = good.clone();
        ver[8] = 99;
        check(&ver, "version 99");
        let mut magic = good.clone();
        magic[0] = b'X';
        check(&magic, "magic");
        let model = encode(
            Kind::Model,
            &ModelFile {
                layout: "thesis35".into(),
                net: state().agent.online().clone(),
                provenance: String::new(),
                levers: Default::default(),
            },
        );
        check(&model, "holds a model file, expected a training checkpoint");
        // A model file of version 2 is still read (as ModelFileV2, without levers); a
        // training state of version 2 is not (TrainState changed).
        let mut v2 = encode(
            Kind::Model,
            &ModelFileV2 {
                layout: "thesis35".into(),
                net: state().agent.online().clone(),
                provenance: String::new(),
            },
        );
        v2[8..12].copy_from_slice(&2u32.to_le_bytes());
        let m = ModelFile::from_bytes(&v2, "m.bin").unwrap();
        assert_eq!(m.levers, crate::policy::dqn::DqnLevers::default());
        assert!(decode::<ModelFile>(&model, Kind::Model, "m.bin").is_ok());
        let mut t2 = good.clone();
        t2[8..12].copy_from_slice(&2u32.to_le_bytes());
        check(&t2, "version 2");
        // A valid checksum over garbage still fails to decode, without a panic.
        let mut junk = good[..HEADER_LEN].to_vec();
        let payload = vec![0xFFu8; 64];
        junk[13..21].copy_from_slice(&(payload.len() as u64).to_le_bytes());
        junk[21..25].copy_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        junk.extend_from_slice(&payload);
        check(&junk, "cannot decode");
    }

    #[test]
    fn newest_valid_skips_damaged_and_prunes_old() {
        let d = tmpdir("dir");
        let cd = CheckpointDir::new(&d, 2);
        let s = state();
        cd.save(10, &s).unwrap();
        cd.save(20, &s).unwrap();
        let p30 = cd.save(30, &s).unwrap();
        assert_eq!(cd.list().len(), 2, "oldest pruned");
        let bytes = fs::read(&p30).unwrap();
        fs::write(&p30, &bytes[..bytes.len() / 2]).unwrap();
        let (got, warnings) = cd.newest_valid();
        let (path, _) = got.unwrap();
        assert!(path.ends_with("ckpt-000000000020.bin"), "{path:?}");
        assert_eq!(warnings.len(), 1);
        assert!(warnings[0].contains("truncated"));
        // A model can be read from either a checkpoint or a model file.
        assert_eq!(
            load_policy_net(&path).unwrap().params(),
            s.agent.online().params()
        );
        let mf = d.join("m.bin");
        write_atomic(
            &mf,
            &encode(
                Kind::Model,
                &ModelFile {
                    layout: "thesis35".into(),
                    net: s.agent.online().clone(),
                    provenance: "test".into(),
                    levers: Default::default(),
                },
            ),
        )
        .unwrap();
        assert_eq!(
            load_policy_net(&mf).unwrap().params(),
            s.agent.online().params()
        );
        fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn load_policy_reports_the_model_layout_and_refuses_a_wrong_width() {
        use rand::SeedableRng;
        let d = tmpdir("layout");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net40 = Mlp::new(&[40, 8, 10], &mut rng).unwrap();
        let write = |name: &str, layout: &str, net: &Mlp| {
            let p = d.join(name);
            let m = ModelFile::new(layout.into(), net.clone(), String::new());
            write_atomic(&p, &encode(Kind::Model, &m)).unwrap();
            p
        };
        let p = write("b40.bin", "boundary40", &net40);
        let (net, l) = load_policy(&p).unwrap();
        assert_eq!(l, ObsLayout::Boundary40);
        assert_eq!(net.input_dim(), 40);
        let p = write("bad.bin", "thesis35", &net40);
        let e = load_policy(&p).unwrap_err().to_string();
        assert!(e.contains("40 inputs") && e.contains("thesis35"), "{e}");
        let s = state();
        let p = d.join("ckpt.bin");
        write_atomic(&p, &encode(Kind::Train, &s)).unwrap();
        assert_eq!(load_policy(&p).unwrap().1, ObsLayout::Thesis35);
        fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn pruning_counts_only_valid_checkpoints_and_keeps_the_newest_valid_one() {
        let d = tmpdir("prune");
        let cd = CheckpointDir::new(&d, 1);
        let s = state();
        let p2000 = cd.save(2000, &s).unwrap();
        // A damaged file named newer than anything the run will write.
        let bytes = fs::read(&p2000).unwrap();
        let damaged = d.join("ckpt-000000009999.bin");
        fs::write(&damaged, &bytes[..1000]).unwrap();
        let p2200 = cd.save(2200, &s).unwrap();
        assert!(p2200.exists(), "the checkpoint just written survives");
        assert!(!p2000.exists(), "the older valid one is pruned (keep 1)");
        assert!(
            damaged.exists(),
            "the damaged one is neither counted nor deleted"
        );
        let (got, warnings) = cd.newest_valid();
        assert_eq!(got.unwrap().0, p2200);
        assert!(
            warnings[0].contains("ckpt-000000009999.bin"),
            "{warnings:?}"
        );
        fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn length_and_kind_errors_say_what_they_found() {
        let good = encode(Kind::Train, &state());
        let mut long = good.clone();
        long.extend_from_slice(&[0u8; 100]);
        let e = decode::<TrainState>(&long, Kind::Train, "f.bin")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("100 bytes too long") && !e.contains("truncated"),
            "{e}"
        );
        let mut odd = good.clone();
        odd[12] = 17;
        let e = decode::<TrainState>(&odd, Kind::Train, "f.bin")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown kind of file (kind byte 17)")
                && e.contains("a training checkpoint"),
            "{e}"
        );
        // A model file of an older format where a checkpoint is asked for: the kind is
        // the mistake, not the version.
        let mut old_model = encode(Kind::Model, &state());
        old_model[8..12].copy_from_slice(&OLDEST_MODEL_VERSION.to_le_bytes());
        let e = decode::<TrainState>(&old_model, Kind::Train, "m.bin")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("holds a model file, expected a training checkpoint"),
            "{e}"
        );
        let e = read::<TrainState>(Path::new("/"), Kind::Train).unwrap_err();
        let chain = format!("{:#}", anyhow_like(&e));
        assert_eq!(chain.matches("os error 21").count(), 1, "{chain}");
    }

    /// The whole `source` chain of an error, as `anyhow`'s `{:#}` prints it.
    fn anyhow_like(e: &dyn std::error::Error) -> String {
        let mut out = e.to_string();
        let mut cur = e.source();
        while let Some(c) = cur {
            out.push_str(": ");
            out.push_str(&c.to_string());
            cur = c.source();
        }
        out
    }

    #[test]
    fn temporaries_of_dead_writers_are_removed_and_live_ones_kept() {
        let d = tmpdir("tmp");
        // A pid far above pid_max is never alive.
        let dead = d.join("ckpt-000000000010.tmp4294967295");
        let own = d.join(format!("ckpt-000000000020.tmp{}", std::process::id()));
        let other = d.join("notes.txt");
        for f in [&dead, &own, &other] {
            fs::write(f, b"x").unwrap();
        }
        let removed = remove_stale_temporaries(&d);
        assert_eq!(removed, vec![dead.clone()]);
        assert!(!dead.exists() && own.exists() && other.exists());
        fs::remove_dir_all(&d).ok();
    }
}
