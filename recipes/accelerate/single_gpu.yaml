# One GPU, one process (the default when no config is given). Launch:
#   accelerate launch --config_file recipes/accelerate/single_gpu.yaml -m mpo.cli train recipes/llm/<recipe>.yaml
# or simply: mpo train recipes/llm/<recipe>.yaml
compute_environment: LOCAL_MACHINE
distributed_type: 'NO'
mixed_precision: bf16
num_processes: 1
num_machines: 1
machine_rank: 0
gpu_ids: '0'
use_cpu: false
debug: false
downcast_bf16: 'no'
