"""The AUV world simulator: obstacles, sonars, vehicle, guidance, scenarios, batched episodes (numpy only).

Importing this package never imports torch, hydra or matplotlib; the submodules are imported on use.
"""
