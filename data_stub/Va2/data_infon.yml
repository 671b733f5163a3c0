val_idx:
- 2000000.png
- 2000001.png
n_total: 2
n_seg_class: 6
seg_classes:
- pole
- road
- road_line
- sidewalk
- pedestrian
- vehicle
seg_colors:
- - 153
  - 153
  - 153
- - 128
  - 64
  - 128
- - 157
  - 234
  - 50
- - 244
  - 35
  - 232
- - 220
  - 20
  - 60
- - 0
  - 0
  - 142
set: A
town: town02
region: west
image_size: 64
seed: 0
