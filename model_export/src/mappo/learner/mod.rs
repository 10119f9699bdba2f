//! The learner: the actor and the critic being trained, their optimisers and
//! the value normaliser; and [`Snapshot`], the networks frozen for acting.
//!
//! # One trainable copy of each network
//!
//! A learner holds each network once, on the autodiff device: the copy the
//! losses are computed with is the copy its optimiser steps. Everything
//! that only runs the networks (acting in rollouts, the values GAE needs,
//! evaluation, export) takes a [`Snapshot`], derived at the point of use
//! with `valid()` (no autodiff, no graph recorded) and carrying the value
//! normaliser of that moment. There is no second copy inside the learner to
//! confuse with the first: an earlier version kept one and computed the
//! value loss with it, so the critic's gradients were empty and it never
//! trained (`tests` below would have caught it).
//!
//! # Determinism and exact resumption
//!
//! Parameters are numbered in visiting order (actor from
//! [`ACTOR_FIRST_ID`], critic from [`CRITIC_FIRST_ID`]) rather than given
//! burn's random ids, so that a learner rebuilt from a checkpoint has the
//! ids the saved Adam moments are keyed by. The mini-batch shuffle of
//! update `k` is drawn from a stream derived from the seed and `k`, so a
//! learner resumed after `k` updates ([`Learner::resume`]) continues
//! exactly as one that never stopped.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use firmware_agent::map::MAX_DEGREE;
use hil_sim::world::derive_seed;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::Transition;
use super::advantage::{ValueNorm, explained_variance, gae, normalise_advantages};
use super::loss::{
    action_log_probs, actor_loss, clip_global_norm, clipped_surrogate, entropy, value_loss,
};
use super::ppo::PpoConfig;
use crate::batch::ObsBatch;
use crate::model::{Actor, ActorConfig, CheckpointError, Critic, CriticConfig, Preset};

/// Why a learner cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error("unknown preset {0:?} (lean or paper)")]
    Preset(String),
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

/// What one update did (means over its mini-batch steps, unless said).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Clipped surrogate loss (without the entropy term).
    pub policy_loss: f32,
    /// Value loss (before its coefficient), in normalised units.
    pub value_loss: f32,
    pub entropy: f32,
    /// `mean((ρ − 1) − ln ρ)`, measured before each step.
    pub approx_kl: f32,
    /// Fraction of samples with `|ρ − 1| > clip`.
    pub clip_fraction: f32,
    /// How much of the returns' variance the values predicted while acting
    /// explained (before this update; see [`explained_variance`]).
    pub explained_variance: f32,
    /// Global gradient norm of the actor and of the critic, before clipping.
    pub actor_grad_norm: f32,
    pub critic_grad_norm: f32,
    /// Samples trained on.
    pub samples: usize,
    /// Gradient steps taken.
    pub steps: usize,
}

/// Actor, critic, their optimisers and the value normaliser (see the
/// module documentation).
pub struct Learner {
    /// Trainable (autodiff device): the only copies.
    actor: Actor,
    critic: Critic,
    actor_optim: ModuleOptimizer,
    critic_optim: ModuleOptimizer,
    value_norm: ValueNorm,
    ppo: PpoConfig,
    state_dim: usize,
    seed: u64,
    /// Updates done since the networks were initialised.
    updates: u64,
    device: Device,
}

/// The networks frozen for acting: no autodiff, the value normaliser of the
/// moment it was taken.
#[derive(Clone)]
pub struct Snapshot {
    actor: Actor,
    critic: Critic,
    value_norm: ValueNorm,
    state_dim: usize,
    device: Device,
}

/// Seed offsets, so the networks and the shuffling draw distinct streams.
const ACTOR_STREAM: u64 = 0x6163_746f_7200_0001;
const CRITIC_STREAM: u64 = 0x6372_6974_6963_0002;
const SHUFFLE_STREAM: u64 = 0x7368_7566_666c_0003;
/// First parameter id of each network (see the module documentation).
pub const ACTOR_FIRST_ID: u64 = 1;
pub const CRITIC_FIRST_ID: u64 = 1 << 32;
const PPO_KEY: &str = "magec.ppo";
const VALUE_NORM_KEY: &str = "magec.value_norm";
const SEED_KEY: &str = "magec.seed";
const UPDATES_KEY: &str = "magec.updates";

impl Learner {
    /// A learner with `preset`'s networks and PPO settings.
    ///
    /// # Panics
    /// If `state_dim` is 0 or absurdly large.
    pub fn new(preset: Preset, state_dim: usize, seed: u64) -> Learner {
        match Learner::with_configs(
            ActorConfig::preset(preset),
            CriticConfig::preset(preset),
            PpoConfig::preset(preset),
            state_dim,
            seed,
        ) {
            Ok(l) => l,
            Err(e) => panic!("{e}"),
        }
    }

    /// A learner from explicit configurations, all checked.
    pub fn with_configs(
        actor: ActorConfig,
        critic: CriticConfig,
        ppo: PpoConfig,
        state_dim: usize,
        seed: u64,
    ) -> Result<Learner, LearnerError> {
        actor.validate()?;
        critic.validate()?;
        ppo.validate().map_err(LearnerError::Config)?;
        if state_dim == 0 || state_dim > 1 << 20 {
            return Err(LearnerError::Config(format!(
                "state_dim {state_dim} is outside 1..=1048576"
            )));
        }
        let device = Device::flex().autodiff();
        let actor = number_params(
            Actor::seeded(&actor, seed ^ ACTOR_STREAM, &device),
            ACTOR_FIRST_ID,
        );
        let critic = number_params(
            Critic::seeded(&critic, state_dim, seed ^ CRITIC_STREAM, &device),
            CRITIC_FIRST_ID,
        );
        let adam = AdamConfig::new().with_epsilon(ppo.adam_eps);
        Ok(Learner {
            actor,
            critic,
            actor_optim: adam.init(),
            critic_optim: adam.init(),
            value_norm: ValueNorm::new(),
            ppo,
            state_dim,
            seed,
            updates: 0,
            device,
        })
    }

    /// A learner for a training configuration (`config.rs`).
    pub fn from_config(
        cfg: &crate::config::TrainConfig,
        state_dim: usize,
    ) -> Result<Learner, LearnerError> {
        let preset =
            Preset::parse(&cfg.preset).ok_or_else(|| LearnerError::Preset(cfg.preset.clone()))?;
        let p = &cfg.ppo;
        let ppo = PpoConfig {
            gamma_per_s: p.gamma_per_s,
            lambda_per_s: p.lambda_per_s,
            epochs: p.epochs,
            minibatches: p.minibatches,
            clip: p.clip as f32,
            entropy_coef: p.entropy_coef as f32,
            value_loss_coef: p.value_coef as f32,
            max_grad_norm: p.max_grad_norm as f32,
            huber_delta: p.huber_delta as f32,
            actor_lr: p.actor_lr,
            critic_lr: p.critic_lr,
            threads: p.threads,
            ..PpoConfig::preset(preset)
        };
        Learner::with_configs(
            cfg.actor.apply(ActorConfig::preset(preset)),
            CriticConfig::preset(preset),
            ppo,
            state_dim,
            cfg.seed,
        )
    }

    pub fn ppo(&self) -> &PpoConfig {
        &self.ppo
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    pub fn value_norm(&self) -> &ValueNorm {
        &self.value_norm
    }

    /// Updates done since the networks were initialised.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Every parameter tensor's values, the actor's then the critic's, in
    /// visiting order: what two learners are compared by.
    pub fn parameters(&self) -> Vec<Vec<f32>> {
        let mut all = parameters(&self.actor);
        all.extend(parameters(&self.critic));
        all
    }

    /// The networks as they are now, frozen for acting (see the module
    /// documentation).
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            actor: self.actor.valid(),
            critic: self.critic.valid(),
            value_norm: self.value_norm.clone(),
            state_dim: self.state_dim,
            device: Device::flex(),
        }
    }

    /// One PPO update on `trajectories` (each one agent's transitions in
    /// time order). Empty input changes nothing.
    pub fn update(&mut self, trajectories: &[Vec<Transition>]) -> UpdateStats {
        // Advantages and returns, per trajectory.
        let mut samples: Vec<(&Transition, f32, f32)> = Vec::new();
        for traj in trajectories {
            let Some(last) = traj.last() else { continue };
            let (train, bootstrap) = if last.done {
                (&traj[..], 0.0)
            } else {
                (&traj[..traj.len() - 1], last.value)
            };
            let col = |f: fn(&Transition) -> f32| train.iter().map(f).collect::<Vec<f32>>();
            let dones: Vec<bool> = train.iter().map(|t| t.done).collect();
            let (adv, ret) = gae(
                &col(|t| t.reward),
                &col(|t| t.value),
                &col(|t| t.dt),
                &dones,
                bootstrap,
                self.ppo.gamma_per_s,
                self.ppo.lambda_per_s,
            );
            samples.extend(train.iter().zip(adv).zip(ret).map(|((t, a), r)| (t, a, r)));
        }
        let n = samples.len();
        if n == 0 {
            return UpdateStats::default();
        }
        let returns: Vec<f32> = samples.iter().map(|s| s.2).collect();
        let acted_values: Vec<f32> = samples.iter().map(|s| s.0.value).collect();
        let ev = explained_variance(&acted_values, &returns);
        // Old predictions in the normaliser's space as it was when acting;
        // then the targets in its updated space.
        let old_values: Vec<f32> = acted_values
            .iter()
            .map(|&v| self.value_norm.normalize(v))
            .collect();
        self.value_norm.update(&returns);
        let targets: Vec<f32> = returns
            .iter()
            .map(|&r| self.value_norm.normalize(r))
            .collect();
        let advantages = normalise_advantages(&samples.iter().map(|s| s.1).collect::<Vec<_>>());

        let chunks = self.ppo.minibatches.clamp(1, n);
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng =
            ChaCha8Rng::seed_from_u64(derive_seed(self.seed ^ SHUFFLE_STREAM, self.updates));
        let mut sums = [0.0f64; 7];
        let mut steps = 0;
        for _ in 0..self.ppo.epochs {
            order.shuffle(&mut rng);
            for c in 0..chunks {
                let idx = &order[c * n / chunks..(c + 1) * n / chunks];
                let step = self.step(idx, &samples, &old_values, &targets, &advantages);
                for (s, x) in sums.iter_mut().zip(step) {
                    *s += x;
                }
                steps += 1;
            }
        }
        self.updates += 1;
        let mean = |i: usize| (sums[i] / steps as f64) as f32;
        UpdateStats {
            policy_loss: mean(0),
            value_loss: mean(1),
            entropy: mean(2),
            approx_kl: mean(3),
            clip_fraction: mean(4),
            explained_variance: ev as f32,
            actor_grad_norm: mean(5),
            critic_grad_norm: mean(6),
            samples: n,
            steps,
        }
    }

    /// One gradient step on the samples `idx`; returns policy loss, value
    /// loss, entropy, approximate KL, clip fraction and the actor's and the
    /// critic's gradient norms. The mini-batch is split over
    /// [`PpoConfig::threads`] threads; each part's loss is weighted by its
    /// share, so the summed gradients are those of the whole mini-batch's
    /// mean loss.
    fn step(
        &mut self,
        idx: &[usize],
        samples: &[(&Transition, f32, f32)],
        old_values: &[f32],
        targets: &[f32],
        advantages: &[f32],
    ) -> [f64; 7] {
        let parts = self.ppo.threads.clamp(1, idx.len());
        let chunk = idx.len().div_ceil(parts);
        let data = StepData {
            samples,
            old_values,
            targets,
            advantages,
            total: idx.len(),
        };
        let results: Vec<PartResult> = if parts == 1 {
            vec![self.part(idx, &data)]
        } else {
            let this = &*self;
            std::thread::scope(|scope| {
                let handles: Vec<_> = idx
                    .chunks(chunk)
                    .map(|part| scope.spawn(|| this.part(part, &data)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .collect()
            })
        };
        let mut stats = [0.0f64; 5];
        let mut grads = results.into_iter().map(|r| {
            for (s, x) in stats.iter_mut().zip(r.stats) {
                *s += x;
            }
            (r.actor, r.critic)
        });
        let (mut actor_grads, mut critic_grads) = grads.next().expect("at least one part");
        for (a, c) in grads {
            add_gradients(&self.actor, &mut actor_grads, a);
            add_gradients(&self.critic, &mut critic_grads, c);
        }
        let max = self.ppo.max_grad_norm;
        let actor_norm = clip_global_norm(&self.actor, &mut actor_grads, max);
        let critic_norm = clip_global_norm(&self.critic, &mut critic_grads, max);
        self.actor = self
            .actor_optim
            .step(self.ppo.actor_lr, self.actor.clone(), actor_grads);
        self.critic = self
            .critic_optim
            .step(self.ppo.critic_lr, self.critic.clone(), critic_grads);
        let [p, v, e, kl, clipped] = stats;
        [p, v, e, kl, clipped, actor_norm, critic_norm]
    }

    /// Forward and backward of one part of a mini-batch: its gradients, and
    /// its share of the step's statistics (means weighted by its size).
    ///
    /// Each part works on a fork of the networks (the same values and
    /// parameter ids, an autodiff graph of its own): parts whose graphs
    /// shared the parameters' leaves would be merged into one graph by
    /// burn's autodiff, whose locks deadlock when two threads then run
    /// backward and record steps at once (seen with burn 0.22).
    fn part(&self, idx: &[usize], d: &StepData) -> PartResult {
        let dev = &self.device;
        let actor = self.actor.clone().fork(dev);
        let critic = self.critic.clone().fork(dev);
        let b = idx.len();
        let weight = b as f64 / d.total as f64;
        let mut batch = ObsBatch::new();
        let mut states = Vec::with_capacity(b * self.state_dim);
        for &i in idx {
            batch.extend(&d.samples[i].0.obs);
            states.extend_from_slice(&d.samples[i].0.state);
        }
        let pick = |v: &[f32]| -> Vec<f32> { idx.iter().map(|&i| v[i]).collect() };
        let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [b]), dev);
        let old_lp_host: Vec<f32> = idx.iter().map(|&i| d.samples[i].0.log_prob).collect();
        let actions: Vec<i64> = idx
            .iter()
            .map(|&i| d.samples[i].0.action.min(MAX_DEGREE - 1) as i64)
            .collect();

        let log_p = log_softmax(actor.logits(&batch, dev), 1);
        let new_lp = action_log_probs(
            log_p.clone(),
            Tensor::<1, Int>::from_data(TensorData::new(actions, [b]), dev),
        );
        let ent = entropy(log_p).mean();
        let surrogate = clipped_surrogate(
            new_lp.clone(),
            t1(old_lp_host.clone()),
            t1(pick(d.advantages)),
            self.ppo.clip,
        );
        let values = critic.values(states_tensor(states, b, self.state_dim, dev));
        let vloss = value_loss(
            values,
            t1(pick(d.old_values)),
            t1(pick(d.targets)),
            self.ppo.clip,
            self.ppo.huber_delta,
            self.ppo.clipped_value_loss,
        );
        let scalar = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        let (p, v, e) = (scalar(&surrogate), scalar(&vloss), scalar(&ent));
        let new_lp_host = new_lp.try_into_vec_as::<f32>().expect("flex reads back");
        let (mut kl, mut clipped) = (0.0f64, 0usize);
        for (new, old) in new_lp_host.iter().zip(&old_lp_host) {
            let delta = (*new - *old) as f64;
            let ratio = delta.exp();
            kl += ratio - 1.0 - delta;
            if (ratio - 1.0).abs() > self.ppo.clip as f64 {
                clipped += 1;
            }
        }
        let total = (actor_loss(surrogate, ent, self.ppo.entropy_coef)
            + vloss.mul_scalar(self.ppo.value_loss_coef))
        .mul_scalar(weight as f32);
        let mut grads = total.backward();
        PartResult {
            actor: GradientsParams::from_module(&mut grads, &actor),
            critic: GradientsParams::from_module(&mut grads, &critic),
            stats: [
                p * weight,
                v * weight,
                e * weight,
                kl / d.total as f64,
                clipped as f64 / d.total as f64,
            ],
        }
    }
}

impl Snapshot {
    /// The actor without autodiff (for export or evaluation).
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The critic without autodiff.
    pub fn critic(&self) -> &Critic {
        &self.critic
    }

    /// An action slot and its log-probability for every graph of `batch`:
    /// sampled from the masked categorical with `rng`, or the most probable
    /// valid slot with `greedy`. A graph without any valid slot (which the
    /// environment never produces) gets slot 0.
    ///
    /// # Panics
    /// If the batch is inconsistent ([`crate::model::validate_batch`]).
    pub fn act(&self, batch: &ObsBatch, rng: &mut impl Rng, greedy: bool) -> Vec<(usize, f32)> {
        if batch.graphs == 0 {
            return Vec::new();
        }
        let logits = self.actor.logits(batch, &self.device);
        let log_p = log_softmax(logits, 1)
            .try_into_vec_as::<f32>()
            .expect("flex reads back");
        (0..batch.graphs)
            .map(|g| {
                let row = &log_p[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
                let mask = &batch.action_mask[g * MAX_DEGREE..(g + 1) * MAX_DEGREE];
                let a = choose(row, mask, rng, greedy);
                (a, row[a])
            })
            .collect()
    }

    /// The critic's (denormalised) value of each state.
    ///
    /// # Panics
    /// If a state is not `state_dim` long.
    pub fn values(&self, states: &[Vec<f32>]) -> Vec<f32> {
        if states.is_empty() {
            return Vec::new();
        }
        let mut flat = Vec::with_capacity(states.len() * self.state_dim);
        for (i, s) in states.iter().enumerate() {
            assert_eq!(
                s.len(),
                self.state_dim,
                "state {i} has {} values, not {}",
                s.len(),
                self.state_dim
            );
            flat.extend_from_slice(s);
        }
        let raw = self
            .critic
            .values(states_tensor(
                flat,
                states.len(),
                self.state_dim,
                &self.device,
            ))
            .try_into_vec_as::<f32>()
            .expect("flex reads back");
        raw.into_iter()
            .map(|v| self.value_norm.denormalize(v))
            .collect()
    }
}

/// What every part of a gradient step reads.
struct StepData<'a> {
    samples: &'a [(&'a Transition, f32, f32)],
    old_values: &'a [f32],
    targets: &'a [f32],
    advantages: &'a [f32],
    /// Samples in the whole mini-batch.
    total: usize,
}

/// One part's gradients and statistics ([`Learner::part`]).
struct PartResult {
    actor: GradientsParams,
    critic: GradientsParams,
    stats: [f64; 5],
}

/// Adds `more`'s gradients of `module`'s parameters into `into`.
fn add_gradients<M: Module>(module: &M, into: &mut GradientsParams, mut more: GradientsParams) {
    struct Add<'a> {
        into: &'a mut GradientsParams,
        more: &'a mut GradientsParams,
    }
    impl ModuleVisitor for Add<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let Some(g) = self.more.remove::<D>(param.id) else {
                return;
            };
            let sum = match self.into.remove::<D>(param.id) {
                Some(mine) => mine + g,
                None => g,
            };
            self.into.register(param.id, sum);
        }
    }
    module.visit(&mut Add {
        into,
        more: &mut more,
    });
}

/// Every float parameter of `module`, in visiting order.
fn parameters<M: Module>(module: &M) -> Vec<Vec<f32>> {
    struct Collect(Vec<Vec<f32>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0
                .push(p.val().try_into_vec_as::<f32>().expect("flex reads back"));
        }
    }
    let mut c = Collect(Vec::new());
    module.visit(&mut c);
    c.0
}

/// Gives `module`'s float parameters the ids `first, first + 1, …` in
/// visiting order (see the module documentation).
fn number_params<M: Module>(module: M, first: u64) -> M {
    struct Number(u64);
    impl ModuleMapper for Number {
        fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.id = ParamId::from(self.0);
            self.0 += 1;
            param
        }
    }
    module.map(&mut Number(first))
}

/// Samples (or, `greedy`, takes the arg-max) among the valid slots of one
/// row of log-probabilities. Ties go to the lowest slot.
fn choose(log_p: &[f32], mask: &[bool], rng: &mut impl Rng, greedy: bool) -> usize {
    let valid = || (0..log_p.len()).filter(|&a| mask[a]);
    let Some(first) = valid().next() else {
        return 0;
    };
    if greedy {
        return valid().fold(
            first,
            |best, a| if log_p[a] > log_p[best] { a } else { best },
        );
    }
    let total: f64 = valid().map(|a| (log_p[a] as f64).exp()).sum();
    let mut u = rng.random::<f64>() * total;
    let mut last = first;
    for a in valid() {
        let p = (log_p[a] as f64).exp();
        if u < p {
            return a;
        }
        u -= p;
        last = a;
    }
    last
}

/// `rows` states of `dim` values, row-major, as a `[rows, dim]` tensor.
fn states_tensor(flat: Vec<f32>, rows: usize, dim: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(flat, [rows, dim]), device)
}

mod files;
#[cfg(test)]
mod tests;

pub use files::optimiser_path;
