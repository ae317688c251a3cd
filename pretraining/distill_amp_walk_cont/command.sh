CL="walk walk_forward turn_left0 turn_left1 turn_right1 walk_x0.7 walk_x0.85 walk_x1.15 walk_x1.3 walk_x1.5 walk_forward_x0.7 walk_forward_x1.3 turn_left0_x0.75 turn_left0_x1.3 jog_b0.25 walk_then_faster walk_then_slower walk_then_stop walk_then_arc2 walk_then_arc4 walk_then_arc8 stand_then_still stand_then_walk stand_then_walk_slow stand_then_arc4 walk_ramp_up walk_ramp_down"
OMP_NUM_THREADS=1 exec nice -n 5 .venv/bin/tasktokens pretrain-distill --motion tasktokens/data/motions_v2 --clips $CL \
  --expert pretraining/distill_amp_pilot/expert_amp_walk_2.13M.pt \
  --init pretraining/distill_amp_pilot/student.pt --expert-warmup-frames 100000 \
  --rollout-latent prior --kl-free-nats 1.0 --jc-pattern 0.25 --prior-action-weight 1.0 --walk-prompts 0.25 \
  --ask-prompts 0.25 --ask-speed-cap 1.5 --rollout-log-std -2.9 --noise-ramp-start 100000 --noise-ramp-frames 200000 \
  --run-dir runs/amp_walk_cont --frames 2545952 --lr-decay-frames 500000 --threads 1
