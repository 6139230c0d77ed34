# Data parallel (DDP) on the GPUs of one machine: each process holds the whole model (bf16 base + LoRA)
# and a quarter of each batch. The thesis trained on 4 GPUs; the recipes' 2 x 32 = 64 pairs per update
# is kept with gradient_accumulation_steps = 32 / num_processes:
#   accelerate launch --config_file recipes/accelerate/ddp.yaml -m mpo.cli train recipes/llm/<recipe>.yaml \
#       training.gradient_accumulation_steps=8
# Change num_processes to the number of GPUs (or pass --num_processes N).
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
mixed_precision: bf16
num_processes: 4
num_machines: 1
machine_rank: 0
gpu_ids: all
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
debug: false
downcast_bf16: 'no'
