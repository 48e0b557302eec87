# pebs-maps: real floor plans -> a map set (polygons, index.json, contact sheet).
#   pebs-maps source=image path=plan.png out=runs/maps/mine
#   pebs-maps source=gibson out=runs/maps/gibson
# Schema: MapsConfig in pebs/cli/maps.py (a misspelt key fails at start-up);
# the pipeline and the meaning of each setting: pebs/world/floorplans.py.
defaults:
  - maps_schema
  - _self_
  - override hydra/job_logging: stdout  # log to the console only, no .log file

source: image  # "image" (path = a plan image, a ROS map .yaml, or a folder of images) or "gibson"
path: null  # the plan or folder (source=image); an unpacked Gibson data folder (source=gibson, default: the installed package)
out: ???  # the map-set directory to write (required)

max_vertices: 100  # most vertices of a saved polygon (the paper: 100)
gap_close_px: 4  # wall openings up to 2 * gap_close_px + 1 image pixels wide are sealed before finding the outside (pixels)
wall_threshold: 0.5  # grey level below which an image pixel is wall (0 black .. 1 white; ROS maps use their own thresholds)
min_component_fraction: 0.05  # enclosed parts smaller than this share of the largest are specks, not components (fraction)
min_region_px: 200  # smallest enclosed region that counts as a part (image pixels)
start_tolerance_px: 1.5  # first Douglas-Peucker simplification tolerance; removes the staircase of slanted walls (image pixels)
tolerance_growth: 1.15  # factor between successive simplification tolerances (ratio > 1)
min_iou: 0.8  # least IoU of the simplified polygon against the traced outline (fraction)
margin: 0.05  # margin of the normalised polygon inside the unit square (unit-square units, SPEC §1)
check_resolutions: [128, 64]  # env raster sizes R at which the free space must be one 4-connected piece (pixels per side)
min_width_px: 1.5  # parts narrower than this are cut off before tracing (pixels of the coarsest check raster; 1.5 at R=64 = 3 at R=128)
metres_per_pixel: null  # scale of plans without a .yaml (metres per image pixel); null: unknown, metre fields stay null
contact_sheet: true  # draw out/contact_sheet.png
progress: true  # show a tqdm progress bar during a bulk import

hydra:
  run:
    dir: .  # write nothing under outputs/: the map set goes to out
  output_subdir: null  # no .hydra/ folder
