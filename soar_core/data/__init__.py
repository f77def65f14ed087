"""What a run reads and writes, without learning anything: the environment registry (`envs`),
demonstrations and their format (`experts`, `episodes`), where they live (`paths`), and a run
folder's files - the learning curve, status and log (`results`) and what "done" means (`done`).

Nothing here imports torch; the report reads run folders through this part."""
