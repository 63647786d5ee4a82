"""The result numbers the paper prints, transcribed once (as strings: the printed digits carry the
paper's rounding), for the parts of ``make tables`` that print them beside ours and for REPORT.md's
opening table (compare/paper/numbers.py). Table 1 lives with its fits (``kbref.fits.TABLE1_PAPER``).
NOT IN PAPER as code; the values are the paper's."""

#: Table 2 (RMS residual, px). Cosmicar is Heikkilä's data3d; Sony is not available.
TABLE2 = {"Cosmicar": {"delta8": "0.061", "p6": "0.107", "p9": "0.055", "p23": "0.052"},
          "Sony": {"delta8": "0.124", "p6": "0.234", "p9": "0.092", "p23": "0.057"}}
#: Section 5.1: p23 backward-model error (maximum displacement, px).
TABLE2_BACKWARD = {"Cosmicar": "2.1e-5", "Sony": "4.6e-4"}
#: Table 3 (RMS residual, px): cameras we do not have.
TABLE3 = {"Watec": {"p6": "0.146", "p9": "0.094", "p23": "0.089"},
          "ORIFL": {"p6": "0.491", "p9": "0.167", "p23": "0.137"}}
#: Section 5.2: p23 backward-model error within the circular images (maximum, px).
TABLE3_BACKWARD = {"Watec": "9.7e-6", "ORIFL": "3.4e-3"}
#: Sections 5.1 and 5.2: RMS projection error of one additional image, after fitting its pose (px).
ADDITIONAL_IMAGE = {"Sony": {"p23": "0.049", "p9": "0.071"}, "ORIFL": {"p23": "0.13", "p9": "0.16"}}
#: Section 5.3: RMS distance between the projected circles' centroids and the projected centres (px).
CENTROID_BIAS = "0.45"
#: Set-up numbers the paper prints (the experiments' inputs, not results), for the pages that quote
#: them (tests/doc_numbers.py): Section 5.2's one-view example and view/point counts, Section 5.3's
#: synthetic set-up.
SETUP = {"fig4_control_points": "60", "table3_views": "12", "watec_points": "680", "orifl_points": "1,780",
         "section53_points": "680", "section53_views": "12", "section53_gray_levels": ("180", "5"),
         "section53_blur_sigma_px": "1", "section53_trials": "10", "section53_noise_max": "15"}
