# DeepSpeed ZeRO stage 3: parameters, gradients and optimizer state partitioned over the GPUs (needs
# `pip install deepspeed` on the GPU machine; it is not part of the pinned CPU environment). Keep 64 pairs
# per update with gradient_accumulation_steps = 32 / num_processes:
#   accelerate launch --config_file recipes/accelerate/deepspeed_zero3.yaml -m mpo.cli train \
#       recipes/llm/<recipe>.yaml training.gradient_accumulation_steps=8
# zero3_save_16bit_model gathers the weights when the final adapter is saved.
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
mixed_precision: bf16
num_processes: 4
num_machines: 1
machine_rank: 0
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
debug: false
downcast_bf16: 'no'
deepspeed_config:
  deepspeed_multinode_launcher: standard
  zero_stage: 3
  zero3_init_flag: true
  zero3_save_16bit_model: true
  offload_optimizer_device: none
  offload_param_device: none
