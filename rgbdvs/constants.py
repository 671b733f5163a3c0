"""Names shared by every module: views, modalities, tasks, classes.

Everything is keyed by these names; position in these tuples is the order used
in every cross-view concatenation (paper Fig. 2: front, left, right, back).
"""

VIEWS = ("front", "left", "right", "back")
# Folder suffixes of the authors' dataset layout (rgb_f, rgb_l, rgb_ri, rgb_r).
VIEW_SUFFIX = {"front": "f", "left": "l", "right": "ri", "back": "r"}
VIEW_LETTER = {"front": "F", "left": "L", "right": "R", "back": "B"}

MODALITY_CHANNELS = {"rgb": 3, "dvs": 2}
TASK_CHANNELS = {"depth": 1, "seg": 6}

CLASSES = ("pole", "road", "road_line", "sidewalk", "pedestrian", "vehicle")

# The models Table 1 compares, in its row order (rgbdvs.models.MODEL_REGISTRY builds them).
PAPER_MODELS = ("A0", "A1", "W-Net")
# Arms beyond the paper (the converged scale): A0 and A1 trained with the class-mean Dice
# (losses "paper_classmean"), to show whether the small classes are learnable at all and, once
# they are learnt, whether the events help on them (the paper's Fig. 4 claim). Arm → its model.
CLASSMEAN_ARMS = {"A0-classmean": "A0", "A1-classmean": "A1"}
CLASSMEAN_ARM = "A1-classmean"  # the arm that reads DVS (ablations)
# W-Net trained by A0/A1's recipe (SGD 0.1, plateau halving, batch 16), beside "W-Net" trained by
# the W-Net paper's (Adam 1e-4, batch 2), which does not fit its training set; the second arm also
# starts its depth heads at zero (MultiViewWNet's zero_init_depth_head). Arm → its recipe in
# rgbdvs.train.WNET_RECIPES.
WNET_SGD_ARM = "W-Net-sgd"
WNET_ZEROHEAD_ARM = "W-Net-sgd-zerohead"
WNET_RECIPE_ARMS = {WNET_SGD_ARM: "sgd", WNET_ZEROHEAD_ARM: "sgd-zerohead"}
WNET_ARMS = ("W-Net", *WNET_RECIPE_ARMS)
ARMS = PAPER_MODELS + tuple(WNET_RECIPE_ARMS) + tuple(CLASSMEAN_ARMS)
# The test metrics of Table 1 (rgbdvs.metrics, Eqs. 8-10), in its column order.
METRICS = ("mae", "iou", "tm")
# A segmentation channel is "on" where its value is > this (strictly, as the authors' IoU):
# rgbdvs.metrics, rgbdvs.evaluate and the palette images of rgbdvs.encoding share the rule.
SEG_THRESHOLD = 0.5
