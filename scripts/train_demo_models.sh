#!/usr/bin/env bash
# Reproduce the demo models and the ablation table of docs/results.md on a CPU.
#
#   scripts/train_demo_models.sh                 # everything, into runs/demo (steps already done are skipped)
#   MD3D_TRAIN_TIME=00:01:00:00 scripts/train_demo_models.sh     # the issue's "about an hour" per model
#   BACKBONES=svd STAGES="generate evaluate" scripts/train_demo_models.sh
#
#   RESUME=1 MD3D_TRAIN_TIME=00:02:00:00 STAGES="train decoder" scripts/train_demo_models.sh   # train on
#   INIT=assets REGION_WEIGHT=4 MD3D_TRAIN_TIME=00:01:10:00 STAGES="train" scripts/train_demo_models.sh
#                                   # fine-tune both conditions from the committed demo weights (same init)
#   DEVICE=cuda PARALLEL=3 MD3D_TRAIN_TIME=00:00:10:00 scripts/train_demo_models.sh   # on a GPU
#   SIZE=128 RUN=runs/demo128 INIT=assets STAGES="data levels" scripts/train_demo_models.sh
#                                   # the committed VAEs' round trip of 128x128 held-out videos (no training)
#   SIZE=128 RUN=runs/demo128 INIT=assets BACKBONES=svd REGION_WEIGHT=4 STAGES=train \
#     MD3D_TRAIN_TIME=00:01:30:00 nice -n 19 scripts/train_demo_models.sh   # both conditions at 128x128
#                                   # from the 64x64 weights (RESUME=1 continues them)
#
# Stages: data (synthetic train + held-out shards), vae (VAE pre-training as an autoencoder), train (the
# denoiser on the frozen VAE: edited-latent model and the first-frame ablation; RESUME=1 continues each
# from its last checkpoint up to MD3D_TRAIN_TIME in all), decoder (fine-tune only the VAE decoder, which
# keeps the latent space the denoisers were trained in, and install it in both exports), generate (held-out
# episodes with their own tracks, re-planned with the linear planner, and re-planned to pick another object
# of the same first frame: a motion the image does not suggest; plus the no-motion level and the VAE round
# trip), evaluate (evaluate.py table), diagnose (python -m md3d.eval.diagnose: why the object is lost),
# docs (docs/results.md + docs/results.json), levels (python -m md3d.eval.diagnose vae_only=true: the
# VAE round trip and the no-motion level of the held-out videos at SIZE, for INIT's exports or, without
# INIT, this run's). Each model trains for MD3D_TRAIN_TIME wall time.
# Recipe knobs (docs/results.md, "Why the object was lost"): REGION_WEIGHT (loss weight of the object's and
# gripper's latent cells; 1 = plain loss), DECODER_REGION_WEIGHT (the same for the decoder's reconstruction
# loss), OBJECT_SOURCE (keep = the paper's edit | erase), CACHE_LATENTS (frozen-VAE latents kept in
# memory), INIT (a folder with demo_<backbone>/ exports: both conditions start from the same weights),
# SIZE (frame height and width of the data and the models: the networks are convolutional, so 64x64
# weights fine-tune at 128; INIT's demo_<backbone>_<SIZE> export is used where there is one), CKPT_EVERY
# and CKPT_KEEP (steps between resumable checkpoints, and how many are kept besides last.ckpt), RESUME=1 (each
# model from its run folder's last.ckpt, else from INIT's demo_<backbone>[_<SIZE>]_train/<condition>.ckpt where
# there is one: a checkpoint committed with the start weights), VAE_PART (the decoder stage fine-tunes
# the decoder, or with `all` the encoder too: a new latent space, so it is not installed in trained exports).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PY:-.venv/bin/python}
RUN=${RUN:-runs/demo}
BACKBONES=${BACKBONES:-"svd cogvideox"}
STAGES=${STAGES:-"data vae train decoder generate evaluate diagnose docs"}
TRAIN_EPISODES=${TRAIN_EPISODES:-240}
TEST_EPISODES=${TEST_EPISODES:-16}
TEST_SEED=${TEST_SEED:-100000}          # held-out scenes: another seed stream than training (seed 0)
# Extra training scenes (seed stream 1) where a distractor is the object picked, so the first frame does not
# say which object moves; MIXED=1 trains on them with the ordinary ones (MIXED=0: ordinary scenes only).
OTHER_EPISODES=${OTHER_EPISODES:-240}
MIXED=${MIXED:-1}
VAE_STEPS=${VAE_STEPS:-3000}
VAE_MINUTES=${VAE_MINUTES:-5}
DECODER_MINUTES=${DECODER_MINUTES:-18}
RESUME=${RESUME:-0}
EMA_DECAY=${EMA_DECAY:-0.999}           # the exported (and sampled) weights are this EMA of the denoiser's
PARALLEL=${PARALLEL:-4}                 # training jobs run side by side (one thread each)
REGION_WEIGHT=${REGION_WEIGHT:-1}
DECODER_REGION_WEIGHT=${DECODER_REGION_WEIGHT:-1}
OBJECT_SOURCE=${OBJECT_SOURCE:-keep}
CACHE_LATENTS=${CACHE_LATENTS:-true}
INIT=${INIT:-}                          # e.g. assets: init_from=assets/demo_<backbone> instead of the VAE run
DEVICE=${DEVICE:-cpu}
SIZE=${SIZE:-64}
CKPT_EVERY=${CKPT_EVERY:-500}
CKPT_KEEP=${CKPT_KEEP:--1}              # step checkpoints kept besides last.ckpt (-1: all, 1: the latest)
VAE_PART=${VAE_PART:-decoder}           # decoder stage: decoder (latent space kept) | all (encoder too)
TRAIN_ARGS=${TRAIN_ARGS:-}              # more train.py overrides for every denoiser
TRAINER=$([ "$DEVICE" = cuda ] && echo gpu || echo cpu)
export MD3D_TRAIN_TIME=${MD3D_TRAIN_TIME:-00:00:15:00}
export MD3D_DEMO_DIR=$RUN
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}   # one thread per process: far faster on a shared CPU
WORLD="source.world.image_size=[$SIZE,$SIZE] source.world.num_frames=9 source.world.nthreads=1"
AT_SIZE="backbone.height=$SIZE backbone.width=$SIZE"

has() { [[ " $STAGES " == *" $1 "* ]]; }
# INIT's export of backbone $1: demo_<backbone>_<SIZE> where INIT has one for this frame size, else demo_<backbone>.
init_export() { if [ -f "$INIT/demo_$1_$SIZE/md3d.json" ]; then echo "$INIT/demo_$1_$SIZE"; else echo "$INIT/demo_$1"; fi; }
# generate skips finished episodes: drop a generated folder older than any file of the model that made it.
stale() { [ ! -f "$2/summary.json" ] || [ -n "$(find "$1" -newer "$2/summary.json" -print -quit)" ]; }
fresh() { if stale "$1" "$2"; then rm -rf "$2"; fi; }
log() { echo "[$(date -u +%H:%M:%S)] $*"; }
mkdir -p "$RUN/logs"

if has data; then
  [ -f "$RUN/data/train/manifest.json" ] || { log "data: $TRAIN_EPISODES training episodes";
    $PY curate.py source=synthetic num_episodes="$TRAIN_EPISODES" seed=0 out_dir="$RUN/data/train" $WORLD progress=false; }
  if (( OTHER_EPISODES > 0 )) && [ ! -f "$RUN/data/train_other/manifest.json" ]; then
    log "data: $OTHER_EPISODES training episodes that pick another object"
    $PY curate.py source=synthetic num_episodes="$OTHER_EPISODES" seed=1 val_fraction=0 out_dir="$RUN/data/train_other" \
      source.world.counterfactual=other_object $WORLD progress=false
  fi
  [ -f "$RUN/data/test/manifest.json" ] || { log "data: $TEST_EPISODES held-out episodes";
    $PY curate.py source=synthetic num_episodes="$TEST_EPISODES" seed="$TEST_SEED" val_fraction=0 \
      out_dir="$RUN/data/test" $WORLD progress=false; }
fi

if has vae; then
  for b in $BACKBONES; do
    [ -f "$RUN/vae_$b/vae_pretrain.json" ] && continue
    log "vae: $b (<= $VAE_MINUTES min)"
    $PY -m md3d.models.vae_pretrain experiment="demo_$b" data_dir="$RUN/data/train" out_dir="$RUN/vae_$b" \
      vae.steps="$VAE_STEPS" vae.max_minutes="$VAE_MINUTES" > "$RUN/logs/vae_$b.log" 2>&1 &
  done
  wait
fi

if has train; then
  data=""
  if [ "$MIXED" = 1 ] && [ -f "$RUN/data/train_other/manifest.json" ]; then
    n=$($PY -c "import json,sys; print(sum(json.load(open(f))['counts']['train'] for f in sys.argv[1:]))" \
      "$RUN/data/train/manifest.json" "$RUN/data/train_other/manifest.json")
    data="data.train_shards=[$RUN/data/train,$RUN/data/train_other] data.val_shards=$RUN/data/train data.epoch_size=$n"
  fi
  jobs_run=0
  for b in $BACKBONES; do
    for cond in edited first_frame; do
      out="$RUN/${b}_$cond"
      resume=""
      if [ "$RESUME" = 1 ] && [ -f "$out/checkpoints/last.ckpt" ]; then
        resume="ckpt_path=$out/checkpoints/last.ckpt"
      elif [ "$RESUME" = 1 ] && [ -n "$INIT" ] && [ -f "$(init_export "$b")_train/$cond.ckpt" ]; then
        resume="ckpt_path=$(init_export "$b")_train/$cond.ckpt"   # a committed checkpoint, into a new run folder
      elif [ -f "$out/export/md3d.json" ]; then
        continue
      fi
      start="backbone.pretrained=$RUN/vae_$b"
      [ -n "$INIT" ] && start="init_from=$(init_export "$b")"
      log "train: $b condition=$cond for $MD3D_TRAIN_TIME ${resume:+(resumed)} from ${start#*=}"
      $PY train.py experiment="demo_$b" condition="$cond" $start logger=csv trainer="$TRAINER" \
        backbone.train.ema_decay="$EMA_DECAY" backbone.train.region_weight="$REGION_WEIGHT" \
        backbone.train.cache_latents="$CACHE_LATENTS" backbone.object_latent.source="$OBJECT_SOURCE" \
        $AT_SIZE callbacks.checkpoint.every_n_train_steps="$CKPT_EVERY" callbacks.checkpoint.save_top_k="$CKPT_KEEP" \
        hydra.run.dir="$out" $resume $data $TRAIN_ARGS \
        >> "$RUN/logs/train_${b}_$cond.log" 2>&1 &
      jobs_run=$((jobs_run + 1))
      if (( jobs_run % PARALLEL == 0 )); then wait; fi
    done
  done
  wait
fi

if has decoder; then
  for b in $BACKBONES; do
    [ -f "$RUN/vae_${b}_decoder/vae_pretrain.json" ] && continue   # done: only installed below
    src="$RUN/vae_$b"
    [ -n "$INIT" ] && src=$(init_export "$b")
    log "decoder: $b from $src (<= $DECODER_MINUTES min, vae.train_part=$VAE_PART)"
    $PY -m md3d.models.vae_pretrain experiment="demo_$b" data_dir="$RUN/data/train" out_dir="$RUN/vae_${b}_decoder" \
      backbone.pretrained="$src" $AT_SIZE vae.train_part="$VAE_PART" vae.steps=100000 vae.max_minutes="$DECODER_MINUTES" \
      vae.region_weight="$DECODER_REGION_WEIGHT" \
      > "$RUN/logs/vae_${b}_decoder.log" 2>&1 &
  done
  wait
  # A new encoder is a new latent space: only a decoder fine-tune is installed in trained denoisers' exports.
  for b in $BACKBONES; do
    [ "$VAE_PART" = decoder ] || break
    for cond in edited first_frame; do
      exp="$RUN/${b}_$cond/export"
      [ -d "$exp" ] || continue
      rm -rf "$exp/vae.tmp" && cp -r "$RUN/vae_${b}_decoder/vae" "$exp/vae.tmp" && rm -rf "$exp/vae" && mv "$exp/vae.tmp" "$exp/vae"
    done
  done
fi

if has generate; then
  # gen NAME COND [ARGS...]: held-out videos of model ${b}_COND into gen/NAME, in the background.
  gen() {
    local name=$1 model="$RUN/${b}_$2/export"; shift 2
    fresh "$model" "$RUN/gen/$name"
    log "generate: $name ${*:-(reference tracks)}"
    $PY -m md3d.eval.generate ckpt="$model" reference="$RUN/data/test" out_dir="$RUN/gen/$name" threads=1 \
      progress=false "$@" > "$RUN/logs/gen_$name.log" 2>&1 &
  }
  for b in $BACKBONES; do
    for cond in edited first_frame; do
      gen "${b}_$cond" "$cond"
      gen "${b}_${cond}_other_object" "$cond" trajectory=other_object  # counterfactual: another object
    done
    gen "${b}_condition" edited mode=condition    # diagnostic: what copying the condition would show
    gen "${b}_vae" edited mode=vae                # diagnostic: the reference through the VAE (perfect denoiser)
    gen "${b}_edited_linear" edited trajectory=replan planner=linear
    wait
  done
  b=$(set -- $BACKBONES; echo "$1")             # levels without a model (any export gives the layout)
  gen no_motion edited mode=static
  gen no_motion_other_object edited mode=static trajectory=other_object
  wait
fi

if has levels; then
  for b in $BACKBONES; do
    model="$RUN/${b}_edited/export"
    [ -n "$INIT" ] && model=$(init_export "$b")
    log "levels: $b VAE round trip and no-motion level at ${SIZE}x$SIZE ($model)"
    $PY -m md3d.eval.diagnose ckpt="$model" reference="$RUN/data/test" out_dir="$RUN/levels_$b" \
      "size=[$SIZE,$SIZE]" vae_only=true > "$RUN/logs/levels_$b.log" 2>&1 &
  done
  wait
fi

if has diagnose; then
  b=$(set -- $BACKBONES; echo "$1")
  log "diagnose: $b"
  $PY -m md3d.eval.diagnose ckpt="$RUN/${b}_edited/export" reference="$RUN/data/test" out_dir="$RUN/diagnosis" \
    "trajectories=[other_object,reference]" figure=3 \
    "generated={edited: $RUN/gen/${b}_edited_other_object, first_frame: $RUN/gen/${b}_first_frame_other_object}" \
    > "$RUN/logs/diagnose.log" 2>&1
fi

if has evaluate; then
  methods=""
  for b in $BACKBONES; do
    methods+="${b}_edited: $RUN/gen/${b}_edited, ${b}_first_frame: $RUN/gen/${b}_first_frame, "
    methods+="${b}_edited_linear: $RUN/gen/${b}_edited_linear, ${b}_condition: $RUN/gen/${b}_condition, "
    methods+="${b}_edited_other_object: $RUN/gen/${b}_edited_other_object, "
    methods+="${b}_first_frame_other_object: $RUN/gen/${b}_first_frame_other_object, "
    [ -d "$RUN/gen/${b}_vae" ] && methods+="${b}_vae: $RUN/gen/${b}_vae, "
  done
  for level in no_motion no_motion_other_object; do
    [ -d "$RUN/gen/$level" ] && methods+="$level: $RUN/gen/$level, "
  done
  log "evaluate"
  $PY evaluate.py "generated={${methods%, }}" reference="$RUN/data/test" out_dir="$RUN/eval" progress=false
  # The linear-planner videos follow their own plan: how well they follow it is the conditioning's
  # fidelity; against the reference they measure how far the linear path is from the A* + CHOMP one.
  $PY evaluate.py "generated={${methods%, }}" reference="$RUN/data/test" out_dir="$RUN/eval_plan" against=plan \
    include_reference=false progress=false
fi

if has docs; then
  log "docs"
  $PY -m md3d.eval.results_doc run_dir="$RUN" out_md=docs/results.md out_json=docs/results.json \
    notes=docs/results_notes.md ${CARRY_FROM:+carry_from=$CARRY_FROM}   # rows of backbones not retrained
fi
log "done: $RUN"
