# The octree (level-of-detail pyramid, empty-space skipping, region queries)
# has no sources yet; its dependency object exists so that the layout and the
# link lines of the harness are already in their final form.
octree_dep = declare_dependency(include_directories : top_inc,
  dependencies : [datasets_dep])
