# Every run gets its own new directory under runs/; sweeps under runs/multirun/, one folder per job,
# and a summary (table + overlaid learning curves) written when the sweep ends.
run:
  dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
sweep:
  dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  subdir: ${hydra.job.num}
job:
  chdir: false
callbacks:
  fresh_run_dir:
    _target_: fnn_torch.sweep.FreshRunDir
  sweep_summary:
    _target_: fnn_torch.sweep.SweepSummary
