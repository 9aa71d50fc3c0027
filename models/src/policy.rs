//! Behaviour-cloning policies: an MLP from a plain input vector to a command vector, trained
//! by regression on demonstrations with candle.
//!
//! - [`Architecture`]: the hidden widths and whether each hidden layer is layer-normalized
//!   (`thin` is 2 × 64 without, `deep` 4 × 256 with).
//! - [`Policy::train`]: inputs and targets standardized with statistics of the training split;
//!   weights drawn from a seeded stream (PyTorch's default uniform bound, 1/√fan-in); a seeded
//!   shuffle each epoch; Adam on the mean squared error; early stopping on a validation split
//!   (the best epoch's weights are kept).
//! - [`Policy::finetune`]: the same loop started from a trained policy's weights and
//!   normalization.
//! - [`Policy::save`] / [`Policy::load`]: safetensors, with a JSON metadata header
//!   ([`PolicyMeta`]: sizes, training settings and report, the dataset's hash).
//!
//! Determinism: on one machine, the same data, architecture and settings give bit-identical
//! weights whatever the thread count. candle's CPU matrix product splits only the output's
//! rows and columns over threads, and every other operation used here runs on one thread, so
//! no sum changes order (tested at 1 and 2 threads, `models/tests/policy.rs`). The matrix
//! product picks its SIMD kernels for the CPU at run time, so another CPU model may round
//! differently.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{D, DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use indicatif::{ProgressBar, ProgressStyle};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// The metadata key of a policy file's header, and the format it names.
const META_KEY: &str = "csa_policy";
const FORMAT: &str = "csa-bc-policy/1";
/// Layer norm's variance floor.
const LN_EPS: f32 = 1e-5;
/// A standard deviation below this is treated as a constant feature (divided by 1).
const MIN_STD: f64 = 1e-8;

/// The network's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Architecture {
    /// Widths of the hidden layers, input side first.
    pub hidden: Vec<usize>,
    /// Layer normalization after each hidden layer's affine map, before its ReLU.
    #[serde(default)]
    pub layer_norm: bool,
}

impl Architecture {
    /// 2 × 64, no normalization.
    pub fn thin() -> Architecture {
        Architecture {
            hidden: vec![64, 64],
            layer_norm: false,
        }
    }

    /// 4 × 256 with layer normalization.
    pub fn deep() -> Architecture {
        Architecture {
            hidden: vec![256; 4],
            layer_norm: true,
        }
    }

    /// Trainable parameters for the given input and output sizes.
    pub fn parameters(&self, inputs: usize, outputs: usize) -> usize {
        let mut fan_in = inputs;
        let mut n = 0;
        for &h in &self.hidden {
            n += fan_in * h + h + if self.layer_norm { 2 * h } else { 0 };
            fan_in = h;
        }
        n + fan_in * outputs + outputs
    }
}

/// How to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seeds the initial weights, the validation split and the shuffles.
    pub seed: u64,
    /// Most passes over the training split.
    pub max_epochs: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    /// Share of the samples held out for early stopping (at least one sample each side).
    pub validation_fraction: f64,
    /// Draw a progress bar over epochs on stderr (not part of the settings: it changes no
    /// number).
    #[serde(skip)]
    pub show_progress: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            max_epochs: 300,
            patience: 25,
            batch_size: 256,
            learning_rate: 1e-3,
            validation_fraction: 0.1,
            show_progress: false,
        }
    }
}

impl TrainConfig {
    /// Checks the settings, naming the first bad one.
    pub fn check(&self) -> Result<(), ModelError> {
        let bad = |field: &'static str, reason: String| ModelError::BadSetting { field, reason };
        if self.max_epochs == 0 {
            return Err(bad("max_epochs", "must be at least 1".into()));
        }
        if self.batch_size == 0 {
            return Err(bad("batch_size", "must be at least 1".into()));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(bad(
                "learning_rate",
                format!("must be positive, got {}", self.learning_rate),
            ));
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return Err(bad(
                "validation_fraction",
                format!("must be in (0, 1), got {}", self.validation_fraction),
            ));
        }
        Ok(())
    }
}

/// Regression samples: `inputs` and `targets` row-major, one row per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub inputs: Vec<f64>,
    pub targets: Vec<f64>,
    pub input_dim: usize,
    pub target_dim: usize,
}

impl Dataset {
    /// An empty dataset of the given widths.
    pub fn new(input_dim: usize, target_dim: usize) -> Dataset {
        Dataset {
            inputs: Vec::new(),
            targets: Vec::new(),
            input_dim,
            target_dim,
        }
    }

    /// Appends one sample; its widths must match.
    pub fn push(&mut self, input: &[f64], target: &[f64]) -> Result<(), ModelError> {
        if input.len() != self.input_dim || target.len() != self.target_dim {
            return Err(ModelError::BadTrainingData {
                model: "policy",
                reason: format!(
                    "sample {} has {} inputs and {} targets, the dataset {} and {}",
                    self.len(),
                    input.len(),
                    target.len(),
                    self.input_dim,
                    self.target_dim
                ),
            });
        }
        self.inputs.extend_from_slice(input);
        self.targets.extend_from_slice(target);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.inputs.len().checked_div(self.input_dim).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends every sample of `other` (same widths).
    pub fn extend(&mut self, other: &Dataset) -> Result<(), ModelError> {
        if (other.input_dim, other.target_dim) != (self.input_dim, self.target_dim) {
            return Err(ModelError::BadTrainingData {
                model: "policy",
                reason: format!(
                    "cannot pool a {}→{} dataset into a {}→{} one",
                    other.input_dim, other.target_dim, self.input_dim, self.target_dim
                ),
            });
        }
        self.inputs.extend_from_slice(&other.inputs);
        self.targets.extend_from_slice(&other.targets);
        Ok(())
    }

    /// FNV-1a (64 bit) over the widths and every value's bits, as 16 hex digits: the name of
    /// this exact data.
    pub fn hash(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        eat(&(self.input_dim as u64).to_le_bytes());
        eat(&(self.target_dim as u64).to_le_bytes());
        for v in self.inputs.iter().chain(&self.targets) {
            eat(&v.to_bits().to_le_bytes());
        }
        format!("{h:016x}")
    }

    fn rows(&self, which: &[usize]) -> (Vec<f32>, Vec<f32>) {
        let (di, dt) = (self.input_dim, self.target_dim);
        let mut x = Vec::with_capacity(which.len() * di);
        let mut y = Vec::with_capacity(which.len() * dt);
        for &r in which {
            x.extend(self.inputs[r * di..(r + 1) * di].iter().map(|&v| v as f32));
            y.extend(self.targets[r * dt..(r + 1) * dt].iter().map(|&v| v as f32));
        }
        (x, y)
    }
}

/// Per-column mean and standard deviation, applied as `(x − mean) / std`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardizer {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl Standardizer {
    fn fit(values: &[f64], dim: usize, rows: &[usize]) -> Standardizer {
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0.0; dim];
        for &r in rows {
            for (m, v) in mean.iter_mut().zip(&values[r * dim..(r + 1) * dim]) {
                *m += v;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0; dim];
        for &r in rows {
            for ((s, v), m) in var
                .iter_mut()
                .zip(&values[r * dim..(r + 1) * dim])
                .zip(&mean)
            {
                *s += (v - m).powi(2);
            }
        }
        let std = var
            .into_iter()
            .map(|s| {
                let sd = (s / n).sqrt();
                if sd < MIN_STD { 1.0 } else { sd }
            })
            .collect();
        Standardizer { mean, std }
    }

    fn tensor(&self, device: &Device) -> candle_core::Result<(Tensor, Tensor)> {
        let to = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        Ok((
            Tensor::from_vec(to(&self.mean), (1, self.mean.len()), device)?,
            Tensor::from_vec(to(&self.std), (1, self.std.len()), device)?,
        ))
    }
}

/// What one training run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    pub train_samples: usize,
    pub validation_samples: usize,
    /// Epochs run, and the one whose weights were kept (1-based; 0 when no epoch improved on
    /// the starting weights, which are then kept).
    pub epochs: usize,
    pub best_epoch: usize,
    /// Mean squared error in standardized target units at the kept weights.
    pub train_loss: f64,
    pub validation_loss: f64,
}

/// One epoch of a training run (`Policy::train_logged`): the mean squared error over the
/// epoch's batches as they were trained (weighted by batch size, standardized units), and
/// the validation loss after the epoch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochLoss {
    /// 1-based, as [`TrainReport::best_epoch`].
    pub epoch: usize,
    pub train_loss: f64,
    pub validation_loss: f64,
}

/// Everything a policy file says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyMeta {
    pub format: String,
    pub architecture: Architecture,
    pub input_dim: usize,
    pub output_dim: usize,
    pub parameters: usize,
    pub input_norm: Standardizer,
    pub output_norm: Standardizer,
    pub training: TrainConfig,
    pub report: TrainReport,
    /// [`Dataset::hash`] of the data it was trained on (the last data, after a finetune).
    pub dataset_hash: String,
    /// Free-form notes from the caller (what the inputs are, where the data came from).
    #[serde(default)]
    pub notes: String,
}

/// One layer's parameters.
#[derive(Debug, Clone)]
struct Layer {
    weight: Var,
    bias: Var,
    /// Layer norm's scale and shift, for normalized hidden layers.
    norm: Option<(Var, Var)>,
}

/// A trained MLP policy.
///
/// Cloning shares the weights' storage (candle's `Var` is a handle); training and finetuning
/// always build fresh weights, so no clone is changed by another's training.
#[derive(Debug, Clone)]
pub struct Policy {
    layers: Vec<Layer>,
    meta: PolicyMeta,
    /// The normalizations as row tensors, for the forward pass.
    norms: [(Tensor, Tensor); 2],
}

fn cerr(context: &'static str) -> impl Fn(candle_core::Error) -> ModelError {
    move |e| ModelError::Backend {
        context,
        reason: e.to_string(),
    }
}

impl Policy {
    /// Trains a new policy on `data` (module docs).
    pub fn train(
        data: &Dataset,
        architecture: &Architecture,
        config: &TrainConfig,
        notes: &str,
    ) -> Result<(Policy, TrainReport), ModelError> {
        Policy::train_logged(data, architecture, config, notes).map(|(p, r, _)| (p, r))
    }

    /// [`Policy::train`], also returning every epoch's losses (the same weights: logging
    /// reads the losses the training computes anyway).
    pub fn train_logged(
        data: &Dataset,
        architecture: &Architecture,
        config: &TrainConfig,
        notes: &str,
    ) -> Result<(Policy, TrainReport, Vec<EpochLoss>), ModelError> {
        config.check()?;
        let (train_rows, val_rows) = split(data, config)?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let layers = init_layers(architecture, data.input_dim, data.target_dim, &mut rng)?;
        let meta = PolicyMeta {
            format: FORMAT.into(),
            architecture: architecture.clone(),
            input_dim: data.input_dim,
            output_dim: data.target_dim,
            parameters: architecture.parameters(data.input_dim, data.target_dim),
            input_norm: Standardizer::fit(&data.inputs, data.input_dim, &train_rows),
            output_norm: Standardizer::fit(&data.targets, data.target_dim, &train_rows),
            training: config.clone(),
            report: TrainReport {
                train_samples: train_rows.len(),
                validation_samples: val_rows.len(),
                epochs: 0,
                best_epoch: 0,
                train_loss: f64::NAN,
                validation_loss: f64::NAN,
            },
            dataset_hash: data.hash(),
            notes: notes.into(),
        };
        let mut policy = Policy::assemble(layers, meta)?;
        let mut log = Vec::new();
        let report = policy.fit(data, &train_rows, &val_rows, config, &mut rng, &mut log)?;
        Ok((policy, report, log))
    }

    /// Continues training from this policy's weights on `data`, keeping its normalization
    /// (the finetune baseline).
    pub fn finetune(
        &self,
        data: &Dataset,
        config: &TrainConfig,
    ) -> Result<(Policy, TrainReport), ModelError> {
        config.check()?;
        if (data.input_dim, data.target_dim) != (self.meta.input_dim, self.meta.output_dim) {
            return Err(ModelError::BadTrainingData {
                model: "policy finetune",
                reason: format!(
                    "data is {}→{}, the policy {}→{}",
                    data.input_dim, data.target_dim, self.meta.input_dim, self.meta.output_dim
                ),
            });
        }
        let (train_rows, val_rows) = split(data, config)?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let layers = self
            .layers
            .iter()
            .map(|l| {
                let copy = |v: &Var| Var::from_tensor(&v.as_tensor().copy()?);
                Ok(Layer {
                    weight: copy(&l.weight)?,
                    bias: copy(&l.bias)?,
                    norm: match &l.norm {
                        Some((g, b)) => Some((copy(g)?, copy(b)?)),
                        None => None,
                    },
                })
            })
            .collect::<candle_core::Result<Vec<_>>>()
            .map_err(cerr("copying weights"))?;
        let mut meta = self.meta.clone();
        meta.training = config.clone();
        meta.dataset_hash = data.hash();
        let mut policy = Policy::assemble(layers, meta)?;
        let report = policy.fit(
            data,
            &train_rows,
            &val_rows,
            config,
            &mut rng,
            &mut Vec::new(),
        )?;
        Ok((policy, report))
    }

    fn assemble(layers: Vec<Layer>, meta: PolicyMeta) -> Result<Policy, ModelError> {
        let device = Device::Cpu;
        let norms = [
            meta.input_norm.tensor(&device),
            meta.output_norm.tensor(&device),
        ];
        let [a, b] = norms;
        Ok(Policy {
            layers,
            meta,
            norms: [
                a.map_err(cerr("normalization"))?,
                b.map_err(cerr("normalization"))?,
            ],
        })
    }

    pub fn meta(&self) -> &PolicyMeta {
        &self.meta
    }

    fn vars(&self) -> Vec<Var> {
        let mut vars = Vec::new();
        for l in &self.layers {
            vars.push(l.weight.clone());
            vars.push(l.bias.clone());
            if let Some((g, b)) = &l.norm {
                vars.push(g.clone());
                vars.push(b.clone());
            }
        }
        vars
    }

    /// The network on standardized inputs, giving standardized outputs.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = h
                .matmul(&l.weight.as_tensor().t()?)?
                .broadcast_add(l.bias.as_tensor())?;
            if i < last {
                if let Some((g, b)) = &l.norm {
                    h = layer_norm(&h, g.as_tensor(), b.as_tensor())?;
                }
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    fn standardized(&self, x: &[f32], rows: usize) -> candle_core::Result<Tensor> {
        let (mean, std) = &self.norms[0];
        Tensor::from_slice(x, (rows, self.meta.input_dim), &Device::Cpu)?
            .broadcast_sub(mean)?
            .broadcast_div(std)
    }

    fn targets(&self, y: &[f32], rows: usize) -> candle_core::Result<Tensor> {
        let (mean, std) = &self.norms[1];
        Tensor::from_slice(y, (rows, self.meta.output_dim), &Device::Cpu)?
            .broadcast_sub(mean)?
            .broadcast_div(std)
    }

    fn loss_on(&self, data: &Dataset, rows: &[usize]) -> candle_core::Result<f64> {
        if rows.is_empty() {
            return Ok(f64::NAN);
        }
        let (x, y) = data.rows(rows);
        let out = self.forward(&self.standardized(&x, rows.len())?)?;
        let target = self.targets(&y, rows.len())?;
        let loss = candle_nn::loss::mse(&out, &target)?;
        Ok(f64::from(loss.to_scalar::<f32>()?))
    }

    fn fit(
        &mut self,
        data: &Dataset,
        train_rows: &[usize],
        val_rows: &[usize],
        config: &TrainConfig,
        rng: &mut ChaCha8Rng,
        log: &mut Vec<EpochLoss>,
    ) -> Result<TrainReport, ModelError> {
        let mut run = || -> candle_core::Result<TrainReport> {
            let mut optimizer = AdamW::new(
                self.vars(),
                ParamsAdamW {
                    lr: config.learning_rate,
                    weight_decay: 0.0,
                    ..ParamsAdamW::default()
                },
            )?;
            let mut order = train_rows.to_vec();
            // The starting weights are epoch 0: a finetune that only hurts keeps them.
            let mut best = (self.loss_on(data, val_rows)?, 0usize, self.snapshot()?);
            let mut epochs = 0;
            let bar = if config.show_progress {
                ProgressBar::new(config.max_epochs as u64)
            } else {
                ProgressBar::hidden()
            };
            bar.set_style(
                ProgressStyle::with_template("training {bar:30} {pos}/{len} epochs {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            for epoch in 1..=config.max_epochs {
                epochs = epoch;
                order.shuffle(rng);
                let mut summed = 0.0;
                for batch in order.chunks(config.batch_size) {
                    let (x, y) = data.rows(batch);
                    let out = self.forward(&self.standardized(&x, batch.len())?)?;
                    let loss = candle_nn::loss::mse(&out, &self.targets(&y, batch.len())?)?;
                    summed += f64::from(loss.to_scalar::<f32>()?) * batch.len() as f64;
                    optimizer.backward_step(&loss)?;
                }
                let val = self.loss_on(data, val_rows)?;
                log.push(EpochLoss {
                    epoch,
                    train_loss: summed / order.len().max(1) as f64,
                    validation_loss: val,
                });
                bar.inc(1);
                bar.set_message(format!("validation loss {val:.4}"));
                if val < best.0 {
                    best = (val, epoch, self.snapshot()?);
                } else if epoch - best.1 >= config.patience {
                    break;
                }
            }
            bar.finish_and_clear();
            self.restore(&best.2)?;
            Ok(TrainReport {
                train_samples: train_rows.len(),
                validation_samples: val_rows.len(),
                epochs,
                best_epoch: best.1,
                train_loss: self.loss_on(data, train_rows)?,
                validation_loss: best.0,
            })
        };
        let report = run().map_err(cerr("training"))?;
        if !(report.train_loss.is_finite() && report.validation_loss.is_finite()) {
            return Err(ModelError::BadTrainingData {
                model: "policy",
                reason: format!(
                    "training diverged (train loss {}, validation loss {}); lower the \
                     learning rate or check the data for non-finite values",
                    report.train_loss, report.validation_loss
                ),
            });
        }
        self.meta.report = report.clone();
        Ok(report)
    }

    fn snapshot(&self) -> candle_core::Result<Vec<Tensor>> {
        self.vars().iter().map(|v| v.as_tensor().copy()).collect()
    }

    fn restore(&self, saved: &[Tensor]) -> candle_core::Result<()> {
        for (v, t) in self.vars().iter().zip(saved) {
            v.set(t)?;
        }
        Ok(())
    }

    /// The command for one input.
    pub fn predict(&self, input: &[f64]) -> Result<Vec<f64>, ModelError> {
        if input.len() != self.meta.input_dim {
            return Err(ModelError::BadInput {
                reason: format!(
                    "{} values for a policy of {} inputs",
                    input.len(),
                    self.meta.input_dim
                ),
            });
        }
        let x: Vec<f32> = input.iter().map(|&v| v as f32).collect();
        let run = || -> candle_core::Result<Vec<f32>> {
            let out = self.forward(&self.standardized(&x, 1)?)?;
            let (mean, std) = &self.norms[1];
            out.broadcast_mul(std)?
                .broadcast_add(mean)?
                .flatten_all()?
                .to_vec1::<f32>()
        };
        Ok(run()
            .map_err(cerr("inference"))?
            .into_iter()
            .map(f64::from)
            .collect())
    }

    /// The mean of several policies' commands (the single-head average baseline).
    pub fn predict_mean(policies: &[Policy], input: &[f64]) -> Result<Vec<f64>, ModelError> {
        let mut sum: Option<Vec<f64>> = None;
        for p in policies {
            let out = p.predict(input)?;
            match &mut sum {
                None => sum = Some(out),
                Some(s) => s.iter_mut().zip(out).for_each(|(a, b)| *a += b),
            }
        }
        let mut mean = sum.ok_or(ModelError::BadInput {
            reason: "no policies to average".into(),
        })?;
        let n = policies.len() as f64;
        mean.iter_mut().for_each(|v| *v /= n);
        Ok(mean)
    }

    /// Every weight as raw bits, in layer order (what the determinism test compares).
    pub fn weight_bits(&self) -> Result<Vec<u32>, ModelError> {
        let mut bits = Vec::new();
        for v in self.vars() {
            let values = v
                .as_tensor()
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .map_err(cerr("reading weights"))?;
            bits.extend(values.into_iter().map(f32::to_bits));
        }
        Ok(bits)
    }

    fn tensors(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (i, l) in self.layers.iter().enumerate() {
            out.insert(format!("layer{i}.weight"), l.weight.as_tensor().clone());
            out.insert(format!("layer{i}.bias"), l.bias.as_tensor().clone());
            if let Some((g, b)) = &l.norm {
                out.insert(format!("layer{i}.norm_scale"), g.as_tensor().clone());
                out.insert(format!("layer{i}.norm_shift"), b.as_tensor().clone());
            }
        }
        out
    }

    /// The policy as safetensors bytes, with [`PolicyMeta`] as JSON in the header.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelError> {
        let meta = serde_json::to_string(&self.meta).map_err(|e| ModelError::Backend {
            context: "policy metadata",
            reason: e.to_string(),
        })?;
        let tensors = self.tensors();
        let mut named: Vec<(&String, &Tensor)> = tensors.iter().collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        safetensors::serialize(named, Some(HashMap::from([(META_KEY.to_string(), meta)]))).map_err(
            |e| ModelError::Backend {
                context: "writing safetensors",
                reason: e.to_string(),
            },
        )
    }

    /// Writes the policy to `path` (the parent folder must exist), atomically.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let bytes = self.to_bytes()?;
        let tmp = path.with_extension("safetensors.tmp");
        let io = |e: std::io::Error| ModelError::File {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        std::fs::write(&tmp, bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Reads a policy written by [`Policy::save`]; any other file is an error naming it.
    pub fn load(path: &Path) -> Result<Policy, ModelError> {
        let bytes = std::fs::read(path).map_err(|e| ModelError::File {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Policy::from_bytes(&bytes).map_err(|reason| ModelError::File {
            path: path.display().to_string(),
            reason,
        })
    }

    /// A policy from the bytes [`Policy::to_bytes`] gave; any other bytes are an error saying
    /// what is wrong with them.
    pub fn from_bytes(bytes: &[u8]) -> Result<Policy, String> {
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| format!("not a safetensors file: {e}"))?;
        let meta_json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(META_KEY))
            .ok_or_else(|| format!("no `{META_KEY}` metadata: not a policy file"))?;
        let meta: PolicyMeta =
            serde_json::from_str(meta_json).map_err(|e| format!("bad policy metadata: {e}"))?;
        if meta.format != FORMAT {
            return Err(format!(
                "policy format `{}`, this build reads `{FORMAT}`",
                meta.format
            ));
        }
        let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)
            .map_err(|e| format!("bad tensors: {e}"))?;
        let get = |name: String, shape: &[usize]| -> Result<Var, String> {
            let t = tensors
                .get(&name)
                .ok_or_else(|| format!("missing tensor `{name}`"))?;
            if t.dims() != shape || t.dtype() != DType::F32 {
                return Err(format!(
                    "tensor `{name}` is {:?} {:?}, expected f32 {shape:?}",
                    t.dtype(),
                    t.dims()
                ));
            }
            Var::from_tensor(t).map_err(|e| e.to_string())
        };
        let mut layers = Vec::new();
        let mut fan_in = meta.input_dim;
        let widths: Vec<usize> = meta
            .architecture
            .hidden
            .iter()
            .copied()
            .chain([meta.output_dim])
            .collect();
        for (i, &w) in widths.iter().enumerate() {
            let hidden = i + 1 < widths.len();
            layers.push(Layer {
                weight: get(format!("layer{i}.weight"), &[w, fan_in])?,
                bias: get(format!("layer{i}.bias"), &[w])?,
                norm: if hidden && meta.architecture.layer_norm {
                    Some((
                        get(format!("layer{i}.norm_scale"), &[w])?,
                        get(format!("layer{i}.norm_shift"), &[w])?,
                    ))
                } else {
                    None
                },
            });
            fan_in = w;
        }
        for (what, norm, dim) in [
            ("input", &meta.input_norm, meta.input_dim),
            ("output", &meta.output_norm, meta.output_dim),
        ] {
            if norm.mean.len() != dim || norm.std.len() != dim {
                return Err(format!(
                    "{what} normalization has {} means and {} deviations for {dim} {what}s",
                    norm.mean.len(),
                    norm.std.len()
                ));
            }
        }
        Policy::assemble(layers, meta).map_err(|e| e.to_string())
    }
}

/// Layer normalization over the last dimension from differentiable primitives.
fn layer_norm(x: &Tensor, scale: &Tensor, shift: &Tensor) -> candle_core::Result<Tensor> {
    let n = x.dim(D::Minus1)? as f64;
    let centred = x.broadcast_sub(&(x.sum_keepdim(D::Minus1)? / n)?)?;
    let var = (centred.sqr()?.sum_keepdim(D::Minus1)? / n)?;
    centred
        .broadcast_div(&(var + f64::from(LN_EPS))?.sqrt()?)?
        .broadcast_mul(scale)?
        .broadcast_add(shift)
}

/// A seeded split of the rows into training and validation.
fn split(data: &Dataset, config: &TrainConfig) -> Result<(Vec<usize>, Vec<usize>), ModelError> {
    let n = data.len();
    if n < 2 {
        return Err(ModelError::BadTrainingData {
            model: "policy",
            reason: format!("{n} samples; need at least 2 (one to train, one to validate)"),
        });
    }
    if data.targets.len() != n * data.target_dim {
        return Err(ModelError::BadTrainingData {
            model: "policy",
            reason: format!(
                "{n} input rows of {} but {} target values ({} rows of {})",
                data.input_dim,
                data.targets.len(),
                data.targets.len() as f64 / data.target_dim as f64,
                data.target_dim
            ),
        });
    }
    let mut rows: Vec<usize> = (0..n).collect();
    rows.shuffle(&mut ChaCha8Rng::seed_from_u64(config.seed ^ SPLIT_STREAM));
    let n_val = ((n as f64 * config.validation_fraction).round() as usize).clamp(1, n - 1);
    let val = rows.split_off(n - n_val);
    rows.sort_unstable();
    let mut val = val;
    val.sort_unstable();
    Ok((rows, val))
}

/// Keeps the split's stream apart from the weights' and the shuffles'.
const SPLIT_STREAM: u64 = 0x5eed_0000_0000_5b17;

fn init_layers(
    architecture: &Architecture,
    inputs: usize,
    outputs: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Layer>, ModelError> {
    if inputs == 0 || outputs == 0 || architecture.hidden.contains(&0) {
        return Err(ModelError::BadSetting {
            field: "architecture",
            reason: format!(
                "every width must be positive: {inputs} inputs, hidden {:?}, {outputs} outputs",
                architecture.hidden
            ),
        });
    }
    let mut layers = Vec::new();
    let mut fan_in = inputs;
    let widths: Vec<usize> = architecture
        .hidden
        .iter()
        .copied()
        .chain([outputs])
        .collect();
    let mut run = |rng: &mut ChaCha8Rng, layers: &mut Vec<Layer>| -> candle_core::Result<()> {
        for (i, &w) in widths.iter().enumerate() {
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n).map(|_| rng.random_range(-bound..bound)).collect()
            };
            let weight = Var::from_tensor(&Tensor::from_vec(
                draw(w * fan_in),
                (w, fan_in),
                &Device::Cpu,
            )?)?;
            let bias = Var::from_tensor(&Tensor::from_vec(draw(w), w, &Device::Cpu)?)?;
            let hidden = i + 1 < widths.len();
            let norm = if hidden && architecture.layer_norm {
                Some((
                    Var::from_tensor(&Tensor::ones(w, DType::F32, &Device::Cpu)?)?,
                    Var::from_tensor(&Tensor::zeros(w, DType::F32, &Device::Cpu)?)?,
                ))
            } else {
                None
            };
            layers.push(Layer { weight, bias, norm });
            fan_in = w;
        }
        Ok(())
    };
    run(rng, &mut layers).map_err(cerr("initializing weights"))?;
    Ok(layers)
}
