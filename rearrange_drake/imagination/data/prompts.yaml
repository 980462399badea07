# The prompt database of the imagination module (paper Sect. III-E.1): a "fill in the gap"
# exercise. Edit freely, or point a scenario at your own copy (imagination.prompts).
# {objects} is filled with the observed classes and counts ("one fork, two knives and one
# spoon"), {adjective} with each adjective in turn, {style} with the style line.
templates:
  - "{objects}, top view of a {adjective} wooden table, {style}"
  - "Top view of a {adjective} white table with {objects}, {style}"
  - "{objects}, view from above of a {adjective} white table, {style}"
  - "View from above of a {adjective} wooden table with {objects}, {style}"
adjectives: [tidy, neatly arranged]
style: "photography, ordered, best quality, photorealistic, hyperdetailed, realistic, 4k"
negative: >-
  duplicate, repeated, worst quality, low quality, food, disordered, disproportioned,
  incomplete, asymmetrical, error, fail, overlap, over, on top of, extra, plate, dish
# Counts are written in words up to the end of this list, in digits beyond it.
number_words: [zero, one, two, three, four, five, six, seven, eight, nine, ten, eleven, twelve,
               thirteen, fourteen, fifteen, sixteen, seventeen, eighteen, nineteen, twenty]
# Nouns whose forms are not "+s": singular and plural as they read in a sentence.
singular: {scissors: pair of scissors}
plural: {knife: knives, mouse: mice, scissors: pairs of scissors, glass: glasses,
         dish: dishes, box: boxes, bus: buses}
