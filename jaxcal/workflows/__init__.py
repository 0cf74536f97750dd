"""Workflows: file in, files out; what each CLI command runs, callable from scripts.

    workflows.adjust.adjust_file(path, out_dir, ...)         jaxcal adjust PROBLEM
    workflows.block.adjust_with_control(model, out_dir, ...) jaxcal adjust MODEL --gcp/--positions
    workflows.sfm.sfm(images_dir, out_dir, ...)              jaxcal sfm IMAGES
    workflows.compare.compare_block(block, out_dir, ...)     jaxcal compare BLOCK

Modules: adjust (one BAL file or COLMAP model), block (load_block, adjust_block,
write_block_outputs: a COLMAP model with ground control), sfm (COLMAP structure from motion,
then the block adjustment), compare (calibration strategies on one block). They compose
`jaxcal.io` (read, write), `jaxcal.ba` (solve) and `jaxcal.block` (control statistics), and
hold the defaults of every choice a command makes, so the CLI only parses arguments and
passes them on. Nothing below imports this package.
"""
