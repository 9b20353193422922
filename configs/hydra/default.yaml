# Every run gets its own new directory under runs/; sweeps under runs/multirun/.
run:
  dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
sweep:
  dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  subdir: ${hydra.job.num}
job:
  chdir: false
