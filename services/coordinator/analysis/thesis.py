"""The thesis' own numbers (chapter 7, as printed), set beside a run's in the report and the verdicts."""

# Chapter 7 of the thesis, as printed: CV errors in cm (mean, std), 3-fold x 500 repeats.
THESIS_CV_CM: dict[str, dict[str, dict[str, tuple[float, float]]]] = {
    "side": {  # Tables 7.2 and 7.3
        "stage1": {"x": (0.3754, 0.6902), "y": (0.2582, 0.5168), "z": (0.298, 0.1287)},
        "two_stage": {"x": (0.7462, 0.8018), "y": (0.6594, 0.6871), "z": (0.7011, 0.4287)},
        "control": {"x": (1.4172, 1.0759), "y": (1.2161, 1.1098), "z": (0.9863, 1.1203)},
    },
    "top": {  # Tables 7.5 and 7.6
        "stage1": {"x": (0.2431, 0.4453), "y": (0.6140, 0.8185), "z": (0.3606, 0.4066)},
        "two_stage": {"x": (0.6713, 0.8885), "y": (0.8317, 0.6759), "z": (0.6667, 0.5098)},
        "control": {"x": (1.3926, 0.9759), "y": (1.2356, 1.1238), "z": (1.0210, 1.2087)},
    },
}

# Success rates of §7.2.2, §7.2.3, §7.3.2, §7.3.3: (successes, attempts).
THESIS_SUCCESS: dict[str, dict[str, tuple[int, int]]] = {
    "side": {"stage1-only": (9, 10), "two-stage": (35, 40)},
    "top": {"stage1-only": (10, 10), "two-stage": (35, 40)},
}

# Tables 7.1 and 7.4: relevant features and their ReliefF weights in x, y, z (None: not listed).
W = tuple[float | None, float | None, float | None]
THESIS_FEATURES: dict[str, dict[str, list[tuple[str, W]]]] = {
    "side": {
        "stage1": [
            ("pos-x", (0.142, 0.15235, 0.0724)),
            ("azimuth-histogram-2", (0.1108, 0.28174, 0.072032)),
            ("minimum-curvature-3", (0.097885, 0.06905, 0.203645)),
            ("max-curvature-7", (0.116914, 0.15235, 0.189726)),
            ("size-z", (0.0118924, 0.0173586, 0.05498)),
            ("shapeIndexHist-13", (0.021176, 0.08417, 0.101555)),
            ("zenith-histogram-5", (0.01691, 0.05498, 0.0835)),
        ],
        "stage2": [
            ("pos-y", (0.027663, 0.014653, 0.026193)),
            ("size-x", (0.1806534, 0.010793, 0.004329)),
            ("size-z", (0.0363765, 0.01945, 0.020156)),
            ("pos-x", (0.0452528, 0.019771, 0.028391)),
            ("max-curvature-min", (0.0575996, 0.038201, 0.027957)),
            ("max-curvature-max", (0.05441, 0.030992, 0.036341)),
            ("zenith-hist-0", (0.0919471, 0.05406, 0.050457)),
            ("Stage1-offset-x", (0.0781851, None, None)),
            ("Stage1-offset-y", (None, 0.001955, None)),
            ("Stage1-offset-z", (None, None, 0.058499)),
        ],
    },
    "top": {
        "stage1": [
            ("azimuth-histogram-2", (0.042261, 0.043715, 0.081257)),
            ("posX", (0.074493, 0.1487792, 0.092685)),
            ("sizeZ", (0.041469, 0.0371963, 0.032757)),
            ("zenith-max", (0.021964, 0.0227086, 0.015426)),
            ("shapeIndexHist-13", (0.026946, 0.0101919, 0.01148)),
            ("posZ", (0.031739, 0.0464673, 0.144823)),
        ],
        "stage2": [
            ("sizeY", (0.0100158, 0.0485481, 0.027101)),
            ("sizeX", (0.071398, 0.0222245, 0.034275)),
            ("MaxCurvatureHist-18", (0.034256, 0.0263685, 0.009715)),
            ("posX", (0.026482, 0.0088496, 0.004509)),
            ("posY", (0.009244, 0.0134686, 0.00556)),
            ("MinCurvatureHist-3", (0.054685, 0.0239432, 0.058273)),
            ("MaxCurvatureHist-17", (0.042723, 0.0172533, 0.01709)),
            ("Stage-1-offset-x", (0.013118, None, None)),
            ("Stage-1-offset-y", (None, 0.0485481, None)),
            ("Stage-1-offset-z", (None, None, 0.014581)),
        ],
    },
}
THESIS_BEST_THRESHOLD = 0.04  # §7.4: the best overall relevancy threshold
