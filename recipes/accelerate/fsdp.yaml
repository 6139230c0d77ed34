# Fully sharded data parallel (FSDP2): parameters, gradients and optimizer state sharded over the GPUs,
# one decoder layer per wrapped unit. For models that do not fit one GPU (or to free memory for longer
# sequences). Keep 64 pairs per update with gradient_accumulation_steps = 32 / num_processes:
#   accelerate launch --config_file recipes/accelerate/fsdp.yaml -m mpo.cli train recipes/llm/<recipe>.yaml \
#       training.gradient_accumulation_steps=8
# The final adapter is gathered to the main process (FULL_STATE_DICT) and saved as RUN_DIR/adapter/.
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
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
fsdp_config:
  fsdp_version: 2
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_cpu_ram_efficient_loading: true
  fsdp_offload_params: false
  fsdp_reshard_after_forward: true
  fsdp_state_dict_type: FULL_STATE_DICT
  fsdp_activation_checkpointing: false
